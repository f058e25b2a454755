//! Text to a talking face: the stages wired together — Festival's utterances, the lip-sync
//! timeline, the morph — producing video frames and audio in presentation order for the
//! pipeline. Runs on the producer thread.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};

use crate::festival::{self, Festival};
use crate::life::{Life, Living};
use crate::lipsync::{Frame, Lipsync};
use crate::model::FaceModel;
use crate::morph::Morpher;
use crate::pipeline::{Media, Picture, PicturePool};

/// Audio goes to the pipeline in chunks of this many samples.
pub const AUDIO_CHUNK: usize = 1024;

/// What was rendered.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Rendered {
    pub frames: u64,
    pub samples: u64,
    /// Whether it ended early: asked to stop, or the pipeline stopped taking media.
    pub cut: bool,
}

/// Renders the frames of one model at a frame rate, reusing its morph buffers: the mouth
/// (the morph), then the eyes and the head (the face's life).
pub struct Renderer<'m> {
    model: &'m FaceModel,
    morpher: Morpher,
    frame: Vec<u8>,
    living: Living,
    pictures: PicturePool,
}

impl<'m> Renderer<'m> {
    pub fn new(model: &'m FaceModel, fps: u32, life: Life) -> Renderer<'m> {
        let (w, h) = (model.width as usize, model.height as usize);
        Renderer {
            model,
            morpher: Morpher::new(w, h),
            frame: vec![0; w * h * 3],
            living: Living::new(model, fps, life),
            pictures: PicturePool::new(),
        }
    }

    pub fn model(&self) -> &'m FaceModel {
        self.model
    }

    /// The picture of `frame`, RGB.
    pub fn draw(&mut self, frame: &Frame) -> &[u8] {
        self.draw_mouth(frame);
        if !self.living.is_still() {
            let rest = self.model.silence();
            let speaking = match &frame.mix {
                Some(mix) => mix
                    .visemes
                    .iter()
                    .zip(&mix.weights)
                    .any(|(&v, &w)| w > 0.0 && v != rest),
                None => frame.from != rest || frame.to != rest,
            };
            self.living
                .apply(self.model, frame.index, speaking, &mut self.frame);
        }
        &self.frame
    }

    /// The picture of `frame` to hand over: [`Renderer::draw`]'s, in a buffer that comes
    /// back to this renderer when the picture is dropped.
    pub fn picture(&mut self, frame: &Frame) -> Picture {
        self.draw(frame);
        self.pictures.copy(&self.frame)
    }

    /// The morph of `frame`'s visemes into the frame buffer.
    fn draw_mouth(&mut self, frame: &Frame) {
        let m = self.model;
        if let Some(mix) = &frame.mix {
            let n = mix.weights.iter().take_while(|w| **w > 0.0).count().max(1);
            let images: Vec<&[u8]> = mix.visemes[..n]
                .iter()
                .map(|&v| m.visemes[v].image.as_raw().as_slice())
                .collect();
            let flow = |i: usize, j: usize| m.flow(mix.visemes[i], mix.visemes[j]);
            self.morpher
                .blend(&images, &mix.weights[..n], &flow, &mut self.frame);
            return;
        }
        let (a, b) = (&m.visemes[frame.from].image, &m.visemes[frame.to].image);
        self.morpher.morph(
            a.as_raw(),
            b.as_raw(),
            m.flow(frame.from, frame.to),
            m.flow(frame.to, frame.from),
            frame.alpha,
            &mut self.frame,
        );
    }
}

/// Sentences Festival may synthesize ahead of the one being drawn.
const SPEECH_AHEAD: usize = 1;

/// Speaks `text` with the face `renderer` draws, its mouth moved by `sync` (a new stream
/// at the renderer's frame rate), handing media to `deliver` (which says whether it was taken) in
/// presentation order: audio in chunks, each frame once the audio before it is handed
/// over. `progress` is told the bytes of text done after each sentence.
///
/// Festival runs on a thread of its own, a sentence ahead: it is another process, and
/// while it synthesizes the next sentence this thread draws the frames of the last one,
/// so Festival's time is not added to the drawing's.
pub fn render(
    festival: &mut Festival,
    text: &str,
    renderer: Renderer,
    sync: Lipsync,
    deliver: &dyn Fn(Media) -> bool,
    stop: &AtomicBool,
    progress: &dyn Fn(usize),
) -> Result<Rendered, festival::Error> {
    let (tx, utterances) = crossbeam_channel::bounded(SPEECH_AHEAD);
    std::thread::scope(|scope| {
        std::thread::Builder::new()
            .name("miketalk-speech".into())
            .spawn_scoped(scope, move || {
                let mut speech = festival.speak(text);
                while !stop.load(Ordering::Relaxed) {
                    let Some(utterance) = speech.next() else {
                        break;
                    };
                    let failed = utterance.is_err();
                    // The drawing thread stopped taking them: it is done.
                    if tx.send((utterance, speech.consumed())).is_err() || failed {
                        break;
                    }
                }
            })
            .map_err(festival::Error::Spawn)?;
        draw_speech(utterances, renderer, sync, deliver, stop, progress)
    })
}

/// The frames and audio of `utterances` (each with the bytes of text done once it is
/// spoken), in presentation order; see [`render`].
fn draw_speech(
    utterances: crossbeam_channel::Receiver<(Result<festival::Utterance, festival::Error>, usize)>,
    mut renderer: Renderer,
    mut sync: Lipsync,
    deliver: &dyn Fn(Media) -> bool,
    stop: &AtomicBool,
    progress: &dyn Fn(usize),
) -> Result<Rendered, festival::Error> {
    let model = renderer.model();
    let fps = sync.fps();
    let map = |p| model.visemes_for(p);
    let mut audio: VecDeque<(u64, Vec<i16>)> = VecDeque::new();
    let mut done = Rendered::default();
    let mut rate = 0u32;
    let send = |item: Media, done: &mut Rendered| {
        let ok = deliver(item);
        done.cut |= !ok;
        ok
    };
    // Sends audio up to frame `index`'s time, then the frame.
    let mut emit = |sync: &mut Lipsync,
                    audio: &mut VecDeque<(u64, Vec<i16>)>,
                    rate: u32,
                    done: &mut Rendered| {
        while let Some(frame) = sync.next_frame() {
            while let Some((offset, _)) = audio.front() {
                // offset / rate <= index / fps, in integers.
                if *offset * u64::from(fps) > frame.index * u64::from(rate) {
                    break;
                }
                let (offset, samples) = audio.pop_front().expect("front exists");
                done.samples += samples.len() as u64;
                if !send(Media::Audio { offset, samples }, done) {
                    return false;
                }
            }
            let rgb = renderer.picture(&frame);
            done.frames += 1;
            if !send(
                Media::Video {
                    index: frame.index,
                    rgb,
                },
                done,
            ) {
                return false;
            }
            if stop.load(Ordering::Relaxed) {
                done.cut = true;
                return false;
            }
        }
        true
    };
    let mut end = 0u64;
    for (utterance, consumed) in utterances {
        let u = utterance?;
        rate = u.sample_rate;
        sync.push(&u, &map);
        for (i, chunk) in u.samples.chunks(AUDIO_CHUNK).enumerate() {
            audio.push_back((u.offset + (i * AUDIO_CHUNK) as u64, chunk.to_vec()));
        }
        end = u.offset + u.samples.len() as u64;
        if !emit(&mut sync, &mut audio, rate, &mut done) {
            return Ok(done);
        }
        progress(consumed);
    }
    if rate > 0 {
        sync.finish(end as f64 / f64::from(rate));
        if !emit(&mut sync, &mut audio, rate, &mut done) {
            return Ok(done);
        }
    }
    while let Some((offset, samples)) = audio.pop_front() {
        done.samples += samples.len() as u64;
        if !send(Media::Audio { offset, samples }, &mut done) {
            break;
        }
    }
    Ok(done)
}
