//! The `miketalk` program: its commands, the daemon (HTTP API, RTSP, WebRTC viewers), and
//! the pipeline runner that puts the plugin's `miketalksrc` into any gst-launch-style
//! description. The face itself is `miketalk_core`'s; the elements are `gstmiketalk`'s.

pub mod cli;
pub mod daemon;
pub mod pipeline;
pub mod webrtc;
