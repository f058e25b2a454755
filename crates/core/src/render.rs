//! Text to a talking face: the stages wired together — Festival's utterances, the lip-sync
//! timeline, the morph — producing video frames and audio in presentation order for the
//! pipeline. Runs on the producer thread.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};

use crate::frame::{Media, Picture, PicturePool, Timebase};
use crate::life::warp::{HeadPose, Warper};
use crate::life::{Life, Living, Voice};
use crate::lipsync::{Frame, Lipsync};
use crate::model::FaceModel;
use crate::morph::Morpher;
use crate::phoneme::Class;
use crate::tts::{self, Speaker};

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
    /// Draws the head of [`Renderer::draw`]'s pictures.
    head: Warper,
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
            head: Warper::new(),
            pictures: PicturePool::new(),
        }
    }

    pub fn model(&self) -> &'m FaceModel {
        self.model
    }

    /// The picture of `frame`, RGB, its head drawn.
    pub fn draw(&mut self, frame: &Frame) -> &[u8] {
        if let Some(head) = self.draw_face(frame) {
            self.head.rgb(&head, &mut self.frame);
        }
        &self.frame
    }

    /// The mouth and the eyes of `frame` into the frame buffer; where its head goes.
    fn draw_face(&mut self, frame: &Frame) -> Option<HeadPose> {
        self.draw_mouth(frame);
        if self.living.is_still() {
            return None;
        }
        let voice = voice(self.model, frame);
        self.living
            .apply(self.model, frame.index, voice, &mut self.frame)
    }

    /// The picture of `frame` to hand over, in a buffer that comes back to this renderer
    /// when the picture is dropped, and where its head goes: [`Renderer::draw`]'s, but
    /// for the head, which is drawn where the picture is converted.
    pub fn picture(&mut self, frame: &Frame) -> (Picture, Option<HeadPose>) {
        let head = self.draw_face(frame);
        (self.pictures.copy(&self.frame), head)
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

/// What the voice does in `frame`, by its leading viseme (the largest weight): silent
/// when it shows nothing but the rest face, a vowel when that viseme's first phoneme is
/// one (Figure 1's monophthongs and diphthongs), else a consonant.
fn voice(model: &FaceModel, frame: &Frame) -> Voice {
    let rest = model.silence();
    let (speaking, leading) = match &frame.mix {
        Some(mix) => {
            let shown = || {
                mix.visemes
                    .iter()
                    .zip(&mix.weights)
                    .filter(|(_, w)| **w > 0.0)
            };
            let leading = shown()
                .max_by(|a, b| a.1.total_cmp(b.1))
                .map_or(rest, |(&v, _)| v);
            (shown().any(|(&v, _)| v != rest), leading)
        }
        None => (
            frame.from != rest || frame.to != rest,
            if frame.alpha < 0.5 {
                frame.from
            } else {
                frame.to
            },
        ),
    };
    if !speaking {
        return Voice::Silent;
    }
    let vowel = model.visemes[leading]
        .phonemes
        .first()
        .is_some_and(|p| matches!(p.class(), Class::Monophthong | Class::Diphthong));
    if vowel {
        Voice::Vowel
    } else {
        Voice::Consonant
    }
}

/// What the face speaks: a text a speech engine (Festival, espeak-ng) synthesizes
/// sentence by sentence, or a recording with its phones, ready as one utterance (drawn the
/// same way, its samples untouched).
pub enum Speech<'a> {
    Text {
        speaker: &'a mut dyn Speaker,
        text: &'a str,
    },
    Recording(crate::speech::Utterance),
    /// Speech heard as it streams in: utterances one after another, each starting where
    /// the last ended (a [`crate::recognize::Listener`]'s), until the sender is dropped.
    Heard(crossbeam_channel::Receiver<crate::speech::Utterance>),
}

/// Sentences the engine may synthesize ahead of the one being drawn.
const SPEECH_AHEAD: usize = 1;

/// Speaks `speech` (a text, or a recording) with the face `renderer` draws, its mouth moved by `sync` (a new stream
/// at the renderer's frame rate), handing media to `deliver` (which says whether it was taken) in
/// presentation order: audio in chunks, each frame once the audio before it is handed
/// over. `progress` is told the bytes of text done after each sentence.
///
/// The work runs as a pipeline of stages, each on what the one before handed it, as
/// GStreamer's own elements run: the speech engine (Festival is another process) a
/// sentence ahead on a thread of its own; the mouth and the eyes on this one; the head
/// where the video pad converts the frame, and the encoders on theirs. Stages side by
/// side keep both cores busy, where sharing out each frame's rows had the cores wait for
/// each other frame after frame.
pub fn render(
    speech: Speech,
    mut renderer: Renderer,
    sync: Lipsync,
    deliver: &(dyn Fn(Media) -> bool + Sync),
    stop: &AtomicBool,
    progress: &dyn Fn(usize),
) -> Result<Rendered, tts::Error> {
    let (tx, utterances) = crossbeam_channel::bounded(SPEECH_AHEAD);
    let model = renderer.model();
    let video = |frame: &Frame| {
        let (rgb, head) = renderer.picture(frame);
        deliver(Media::Video {
            index: frame.index,
            rgb,
            head,
        })
    };
    std::thread::scope(|scope| {
        std::thread::Builder::new()
            .name("miketalk-speech".into())
            .spawn_scoped(scope, move || match speech {
                Speech::Text { speaker, text } => {
                    let mut speech = tts::Speech::new(speaker, text);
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
                }
                // A recording is one utterance; nothing of a text is consumed.
                Speech::Recording(utterance) => {
                    let _ = tx.send((Ok(utterance), 0));
                }
                Speech::Heard(heard) => {
                    for utterance in heard {
                        if stop.load(Ordering::Relaxed) || tx.send((Ok(utterance), 0)).is_err() {
                            break;
                        }
                    }
                }
            })
            .map_err(tts::Error::Spawn)?;
        draw_speech(utterances, model, sync, video, deliver, stop, progress)
    })
}

/// The frames (to `video`) and audio of `utterances` (each with the bytes of text done
/// once it is spoken), in presentation order; see [`render`].
fn draw_speech(
    utterances: crossbeam_channel::Receiver<(Result<crate::speech::Utterance, tts::Error>, usize)>,
    model: &FaceModel,
    mut sync: Lipsync,
    mut video: impl FnMut(&Frame) -> bool,
    deliver: &dyn Fn(Media) -> bool,
    stop: &AtomicBool,
    progress: &dyn Fn(usize),
) -> Result<Rendered, tts::Error> {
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
                // Audio up to the sample frame `index`'s start falls in.
                if *offset > Timebase::new(fps, rate).frame_first_sample(frame.index) {
                    break;
                }
                let (offset, samples) = audio.pop_front().expect("front exists");
                done.samples += samples.len() as u64;
                if !send(Media::Audio { offset, samples }, done) {
                    return false;
                }
            }
            done.frames += 1;
            if !video(&frame) {
                done.cut = true;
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
