//! `miketalk`: a filter from text to a talking face. Text buffers (`text/x-raw,
//! format=utf8`) come in on its sink pad; each is spoken, on the same two pads as
//! `miketalksrc`'s, `video` and `audio`, from the input's PTS where it has one.

mod imp;

use gstreamer as gst;
use gstreamer::glib;
use gstreamer::prelude::*;

glib::wrapper! {
    pub struct Miketalk(ObjectSubclass<imp::Miketalk>) @extends gst::Element, gst::Object;
}

pub fn register(plugin: &gst::Plugin) -> Result<(), glib::BoolError> {
    gst::Element::register(
        Some(plugin),
        "miketalk",
        gst::Rank::NONE,
        Miketalk::static_type(),
    )
}
