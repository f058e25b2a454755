//! `miketalksrc`: a source element speaking a text as a talking face, on two pads:
//! `video` (raw RGB at the model's size) and `audio` (Festival's S16LE mono).

mod imp;

use gstreamer as gst;
use gstreamer::glib;
use gstreamer::prelude::*;

glib::wrapper! {
    pub struct MiketalkSrc(ObjectSubclass<imp::MiketalkSrc>) @extends gst::Element, gst::Object;
}

pub fn register(plugin: &gst::Plugin) -> Result<(), glib::BoolError> {
    gst::Element::register(
        Some(plugin),
        "miketalksrc",
        gst::Rank::NONE,
        MiketalkSrc::static_type(),
    )
}
