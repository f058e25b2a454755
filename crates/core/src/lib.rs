//! miketalk's core: text to the frames of a talking face, after MikeTalk (Ezzat & Poggio,
//! "Visual Speech Synthesis by Morphing Visemes"), with no media pipeline and no network.
//!
//! The modules follow the data path, each knowing nothing of the stages after it:
//!
//! - text to phones: [`speech`] (utterances, sentences), [`phoneme`] (phone sets and the
//!   paper's labels), [`festival`], [`tts`] (the [`tts::Speaker`] engines), and, for a
//!   recording, [`recording`], [`timings`] and [`recognize`];
//! - phones to a lip trajectory: [`lipsync`];
//! - the face: [`flow`] (optical flow), [`morph`], [`model`] (visemes, eyes and their
//!   flows, built from a video by [`video`] and [`register`]), [`life`] (blinks, the head);
//! - frames: [`render`] (utterances to frames and samples), [`frame`], [`color`].
//!
//! GStreamer is used here only to decode: audio files into samples ([`recording`]) and a
//! video into frames ([`video`]).

// Text to phones.
pub mod festival;
pub mod phoneme;
pub mod recognize;
pub mod recording;
pub mod speech;
pub mod timings;
pub mod tts;

// Phones to a lip trajectory.
pub mod lipsync;

// The face.
pub mod flow;
pub mod life;
pub mod model;
pub mod morph;
pub mod register;
pub mod video;

// Frames.
pub mod color;
pub mod frame;
pub mod label;
pub mod render;

// Shared by all.
pub mod child;
pub mod input;
pub mod leftovers;
pub mod paths;
