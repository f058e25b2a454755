//! miketalk: a text-to-audiovisual speech synthesizer after MikeTalk (Ezzat & Poggio,
//! "Visual Speech Synthesis by Morphing Visemes"): text in, a talking face reading it out.

pub mod cli;
pub mod color;
pub mod daemon;
pub mod festival;
pub mod flow;
pub mod input;
pub mod leftovers;
pub mod life;
pub mod lipsync;
pub mod live;
pub mod model;
pub mod morph;
pub mod paths;
pub mod phoneme;
pub mod pipeline;
pub mod plugin;
pub mod recognize;
pub mod recording;
pub mod register;
pub mod render;
pub mod timings;
pub mod tts;
pub mod video;
pub mod webrtc;
