//! The GStreamer plugin `miketalk` (libgstmiketalk.so): its elements, registered when
//! GStreamer loads the library from its plugin path, or statically by the binary.

pub mod miketalksrc;

use gstreamer as gst;

fn plugin_init(plugin: &gst::Plugin) -> Result<(), gst::glib::BoolError> {
    miketalksrc::register(plugin)
}

// The crate declares no licence; GStreamer accepts "unknown" and shows it as such.
gst::plugin_define!(
    miketalk,
    "Text to a talking face: Festival speech and a face morphed between visemes",
    plugin_init,
    env!("CARGO_PKG_VERSION"),
    "unknown",
    "miketalk",
    "miketalk",
    "miketalk"
);

/// Registers the plugin's elements in this process, for a program linked with the
/// library rather than loading it from GST_PLUGIN_PATH. Call after `gst::init`; calling
/// it again is harmless.
pub fn register_static() -> Result<(), gst::glib::BoolError> {
    if gst::ElementFactory::find("miketalksrc").is_some() {
        return Ok(());
    }
    plugin_register_static()
}
