//! A recording in: any audio file GStreamer decodes (wav, mp3, ogg, m4a …), as the mono
//! 16-bit samples the face's audio pad carries, and as an utterance the renderer draws.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

use gstreamer as gst;
use gstreamer::prelude::*;
use gstreamer_app as gst_app;
use gstreamer_audio as gst_audio;

use crate::phoneme::{PhoneSet, Phoneme};
use crate::speech::{Phone, Utterance};
use crate::timings::{self, Timings};

/// The rates the MP4 template's AAC encoder (avenc_aac) takes: a recording at one of them
/// keeps its own, so its samples reach the encoder untouched.
pub const ENCODER_RATES: [u32; 13] = [
    96000, 88200, 64000, 48000, 44100, 32000, 24000, 22050, 16000, 12000, 11025, 8000, 7350,
];
/// Where a recording at any other rate is resampled to.
pub const FALLBACK_RATE: u32 = 48000;

/// The rates and channel counts a recording may have; its caps are checked against them
/// before anything converts it.
pub const RATES: std::ops::RangeInclusive<i32> = 1_000..=384_000;
pub const CHANNELS: std::ops::RangeInclusive<i32> = 1..=8;
const RATES_AND_CHANNELS: &str = "1000–384000 Hz and 1–8 channels";
/// The longest recording `say` and the elements take, in seconds (the daemon takes less):
/// an hour, 330 MB of samples at 48 kHz, where a small file claiming days stops.
pub const LONGEST_SECONDS: u64 = 3600;

/// A decoded recording: mono signed 16-bit PCM.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recording {
    pub sample_rate: u32,
    pub samples: Vec<i16>,
}

impl Recording {
    /// Its length in seconds.
    pub fn duration(&self) -> f64 {
        self.samples.len() as f64 / f64::from(self.sample_rate)
    }

    /// The utterance that speaks it with `phones` (from 0 s): no text, no words, the
    /// recording's samples as they are.
    pub fn utterance(self, phones: Vec<Phone>) -> Utterance {
        Utterance {
            text: String::new(),
            phones,
            words: Vec::new(),
            sample_rate: self.sample_rate,
            samples: self.samples,
            offset: 0,
        }
    }
}

/// Why a recording cannot be had; each one sentence naming the file.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{file}: there is no such file")]
    Missing { file: String },
    #[error("{file}: cannot read it: {source}")]
    Io {
        file: String,
        source: std::io::Error,
    },
    #[error("{file}: GStreamer cannot decode it as audio ({detail})")]
    NotAudio { file: String, detail: String },
    /// Its header claims a rate or a channel count no recording has (a hostile file's
    /// 2³¹ Hz makes the resampler ask for hundreds of gigabytes).
    #[error(
        "{file}: its audio is {detail}, outside the {} taken here",
        RATES_AND_CHANNELS
    )]
    Unsupported { file: String, detail: String },
    #[error("{file}: it holds no audio")]
    Empty { file: String },
    #[error("{file}: the decoding pipeline failed: {detail}")]
    Pipeline { file: String, detail: String },
    #[error("{file}: it is longer than {seconds} s, the most taken here")]
    TooLong { file: String, seconds: u64 },
    #[error("{file}: decoding it took over {seconds} s")]
    TooSlow { file: String, seconds: u64 },
    /// The timing file's own sentence, which names the file.
    #[error(transparent)]
    Timings(#[from] timings::Error),
}

/// A recording made ready to render: its utterance, and what was repaired or guessed on
/// the way, each a sentence to show after the file's name.
#[derive(Debug)]
pub struct Voiced {
    pub utterance: Utterance,
    /// `(file, warning)`: the timing file's, or the recording's for the energy guess.
    pub warnings: Vec<(String, String)>,
}

/// How a recording is decoded: at which rate, and within what bounds. The default keeps the
/// file's own rate where the encoder takes it and takes at most [`LONGEST_SECONDS`].
#[derive(Debug, Clone, Copy)]
pub struct Decoding {
    /// The rate to decode at (a live stream's); `None`: [`target_rate`] of the file's.
    pub rate: Option<u32>,
    /// The longest recording taken, in seconds.
    pub longest: Option<u64>,
    /// The longest decoding may take.
    pub within: Option<std::time::Duration>,
}

impl Default for Decoding {
    fn default() -> Decoding {
        Decoding {
            rate: None,
            longest: Some(LONGEST_SECONDS),
            within: None,
        }
    }
}

/// Why `caps` are no recording's, as the middle of [`Error::Unsupported`]'s sentence.
fn unsupported(caps: &gst::CapsRef) -> Option<String> {
    let s = caps.structure(0)?;
    let rate = s.get::<i32>("rate").ok();
    let channels = s.get::<i32>("channels").ok();
    match (rate, channels) {
        (Some(r), _) if !RATES.contains(&r) => Some(format!("at {r} Hz")),
        (_, Some(c)) if !CHANNELS.contains(&c) => Some(format!("in {c} channels")),
        _ => None,
    }
}

/// The recording at `audio` with the phones of the timing file at `timings` (its format and
/// phone set detected where not given), fitted to the audio's length; with no timing file,
/// the jaw follows the voice's loudness ([`loudness_phones`]).
pub fn voiced(
    audio: &Path,
    timings: Option<&Path>,
    format: Option<timings::Format>,
    set: Option<PhoneSet>,
) -> Result<Voiced, Error> {
    voiced_with(audio, timings, (format, set), Decoding::default())
}

/// [`voiced`], decoded as `decoding` says.
pub fn voiced_with(
    audio: &Path,
    timings: Option<&Path>,
    (format, set): (Option<timings::Format>, Option<PhoneSet>),
    decoding: Decoding,
) -> Result<Voiced, Error> {
    // The timing file first: it is the likelier to be wrong, and cheaper to read.
    let read = timings
        .map(|path| {
            let longest = decoding.longest.unwrap_or(LONGEST_SECONDS);
            timings::read_within(path, (format, set), longest).map(|t| (path, t))
        })
        .transpose()?;
    let recording = decode_with(audio, decoding)?;
    let seconds = recording.duration();
    let (phones, warnings) = match read {
        Some((path, mut t)) => {
            t.fit(seconds).map_err(|mut e| {
                e.file = Some(path.display().to_string());
                e
            })?;
            let Timings {
                phones, warnings, ..
            } = t;
            let file = path.display().to_string();
            (
                phones,
                warnings.into_iter().map(|w| (file.clone(), w)).collect(),
            )
        }
        None => (loudness_phones(&recording), Vec::new()),
    };
    Ok(Voiced {
        utterance: recording.utterance(phones),
        warnings,
    })
}

/// The rate a recording at `rate` is decoded at: its own if the encoder takes it.
pub fn target_rate(rate: u32) -> u32 {
    if ENCODER_RATES.contains(&rate) {
        rate
    } else {
        FALLBACK_RATE
    }
}

/// Decodes the audio file at `path` to mono S16LE, at its own rate where the encoder takes
/// it, else at [`FALLBACK_RATE`].
pub fn decode(path: &Path) -> Result<Recording, Error> {
    decode_with(path, Decoding::default())
}

/// Decodes the audio file at `path` to mono S16LE as `decoding` says.
pub fn decode_with(path: &Path, decoding: Decoding) -> Result<Recording, Error> {
    let file = path.display().to_string();
    // filesrc would block opening a FIFO, and read a device without end.
    match crate::input::check_regular(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Err(Error::Missing { file }),
        Err(e) => return Err(Error::Io { file, source: e }),
        Ok(_) => {}
    }
    let failed = |detail: String| Error::Pipeline {
        file: file.clone(),
        detail,
    };
    gst::init().map_err(|e| failed(e.to_string()))?;
    let make = |name: &str| {
        gst::ElementFactory::make(name)
            .build()
            .map_err(|e| failed(format!("no {name} element: {e}")))
    };
    let pipeline = gst::Pipeline::new();
    let src = make("filesrc")?;
    src.set_property("location", path.display().to_string());
    let decode = make("decodebin")?;
    let convert = make("audioconvert")?;
    let resample = make("audioresample")?;
    let filter = make("capsfilter")?;
    let sink = gst_app::AppSink::builder().sync(false).build();
    pipeline
        .add_many([
            &src,
            &decode,
            &convert,
            &resample,
            &filter,
            sink.upcast_ref(),
        ])
        .map_err(|e| failed(e.to_string()))?;
    src.link(&decode).map_err(|e| failed(e.to_string()))?;
    gst::Element::link_many([&convert, &resample, &filter, sink.upcast_ref()])
        .map_err(|e| failed(e.to_string()))?;

    // The decoder's pad says the file's rate: the caps are fixed then, before any sample
    // flows, so the rate kept or chosen is set once. Only the first audio stream is taken.
    // Caps no recording has are held back from the converters (a stream without caps
    // fails, not-negotiated) and named in the error.
    let bus = pipeline.bus().ok_or_else(|| failed("no bus".into()))?;
    let refused = Refused {
        why: Default::default(),
        bus: bus.clone(),
    };
    let refusing = refused.clone();
    let (convert_weak, filter_weak) = (convert.downgrade(), filter.downgrade());
    decode.connect_pad_added(move |_, pad| {
        let (Some(convert), Some(filter)) = (convert_weak.upgrade(), filter_weak.upgrade()) else {
            return;
        };
        let caps = pad.current_caps().or_else(|| Some(pad.query_caps(None)));
        let Some(s) = caps.as_ref().and_then(|c| c.structure(0)) else {
            return;
        };
        if !s.name().starts_with("audio/") {
            return;
        }
        let Some(sink_pad) = convert.static_pad("sink") else {
            return;
        };
        if sink_pad.is_linked() {
            return;
        }
        if let Some(why) = caps.as_ref().and_then(|c| unsupported(c)) {
            refusing.refuse(why);
            return;
        }
        let on_caps = refusing.clone();
        pad.add_probe(gst::PadProbeType::EVENT_DOWNSTREAM, move |_, info| {
            let Some(gst::PadProbeData::Event(event)) = &info.data else {
                return gst::PadProbeReturn::Ok;
            };
            let gst::EventView::Caps(c) = event.view() else {
                return gst::PadProbeReturn::Ok;
            };
            match unsupported(c.caps()) {
                Some(why) => {
                    on_caps.refuse(why);
                    gst::PadProbeReturn::Drop
                }
                None => gst::PadProbeReturn::Ok,
            }
        });
        let rate = decoding.rate.unwrap_or_else(|| {
            s.get::<i32>("rate").map_or(FALLBACK_RATE, |r| {
                target_rate(u32::try_from(r).unwrap_or(FALLBACK_RATE))
            })
        });
        let wanted = gst_audio::AudioCapsBuilder::new_interleaved()
            .format(gst_audio::AudioFormat::S16le)
            .channels(1)
            .rate(rate as i32)
            .build();
        filter.set_property("caps", &wanted);
        let _ = pad.link(&sink_pad);
    });

    // Samples are gathered as they come; the bus says when it is over (EOS) or failed, so
    // a file that never reaches the sink (no audio stream) ends with its error too.
    // Past the longest taken, the sink fails the stream: a small file that decodes to hours
    // is not held in memory.
    let gathered = std::sync::Arc::new(std::sync::Mutex::new((0u32, Vec::<i16>::new())));
    let into = std::sync::Arc::clone(&gathered);
    let too_long = std::sync::Arc::new(AtomicBool::new(false));
    let over = std::sync::Arc::clone(&too_long);
    sink.set_callbacks(
        gst_app::AppSinkCallbacks::builder()
            .new_sample(move |sink| {
                let sample = sink.pull_sample().map_err(|_| gst::FlowError::Eos)?;
                let mut got = into.lock().map_err(|_| gst::FlowError::Error)?;
                if got.0 == 0
                    && let Some(info) = sample
                        .caps()
                        .and_then(|c| gst_audio::AudioInfo::from_caps(c).ok())
                {
                    got.0 = info.rate();
                }
                if let Some(buffer) = sample.buffer() {
                    let map = buffer.map_readable().map_err(|_| gst::FlowError::Error)?;
                    got.1.extend(
                        map.chunks_exact(2)
                            .map(|b| i16::from_le_bytes([b[0], b[1]])),
                    );
                }
                if let Some(longest) = decoding.longest
                    && got.1.len() as u64 > longest * u64::from(got.0)
                {
                    over.store(true, Ordering::SeqCst);
                    return Err(gst::FlowError::Error);
                }
                Ok(gst::FlowSuccess::Ok)
            })
            .build(),
    );
    let started = pipeline.set_state(gst::State::Playing);
    let error = match started {
        Err(_) => Some(bus_error(&bus).unwrap_or_else(|| "it would not start playing".into())),
        Ok(_) => {
            let within = decoding
                .within
                .map(|w| gst::ClockTime::from_nseconds(w.as_nanos() as u64));
            match bus
                .iter_timed_filtered(within, &[gst::MessageType::Eos, gst::MessageType::Error])
                .next()
            {
                None => {
                    let _ = pipeline.set_state(gst::State::Null);
                    let seconds = decoding.within.map_or(0, |w| w.as_secs());
                    return Err(Error::TooSlow { file, seconds });
                }
                Some(m) => match m.view() {
                    gst::MessageView::Error(e) => Some(e.error().to_string()),
                    _ => None,
                },
            }
        }
    };
    let _ = pipeline.set_state(gst::State::Null);
    if let Some(detail) = refused.take() {
        return Err(Error::Unsupported { file, detail });
    }
    if too_long.load(Ordering::SeqCst) {
        let seconds = decoding.longest.unwrap_or(0);
        return Err(Error::TooLong { file, seconds });
    }
    if let Some(detail) = error {
        return Err(Error::NotAudio { file, detail });
    }
    let (sample_rate, samples) = std::mem::take(
        &mut *gathered
            .lock()
            .map_err(|_| failed("the sink's thread panicked".into()))?,
    );
    if samples.is_empty() || sample_rate == 0 {
        return Err(Error::Empty { file });
    }
    Ok(Recording {
        sample_rate,
        samples,
    })
}

/// Why a stream's caps were refused, first reason kept; each refusal is posted on the bus
/// as an error, so the wait for the end stops at once (decodebin may keep a child's
/// not-linked error to itself).
#[derive(Clone)]
struct Refused {
    why: std::sync::Arc<std::sync::Mutex<Option<String>>>,
    bus: gst::Bus,
}

impl Refused {
    fn refuse(&self, why: String) {
        let Ok(why) = self.why.lock().map(|mut w| w.get_or_insert(why).clone()) else {
            return;
        };
        let _ = self
            .bus
            .post(gst::message::Error::builder(gst::StreamError::Format, &why).build());
    }

    fn take(&self) -> Option<String> {
        self.why.lock().ok().and_then(|mut w| w.take())
    }
}

/// The first error the bus holds, if any.
fn bus_error(bus: &gst::Bus) -> Option<String> {
    bus.iter_filtered(&[gst::MessageType::Error])
        .next()
        .and_then(|m| match m.view() {
            gst::MessageView::Error(e) => Some(e.error().to_string()),
            _ => None,
        })
}

/// The loudness guess's hop: 10 ms, as speech analysis frames go.
const HOP_SECONDS: f64 = 0.01;
/// Hops averaged into the loudness the jaw follows: 50 ms, so it does not flutter.
const SMOOTH_HOPS: usize = 5;
/// The shortest mouth shape held: 60 ms, about the shortest phone.
const MIN_SEGMENT_SECONDS: f64 = 0.06;
/// Below the voice's range (between its quiet floor and loud peak) by this fraction: rest.
const BANDS: [(f64, Phoneme); 3] = [
    (0.15, Phoneme::Silence),
    (0.35, Phoneme::M),
    (0.65, Phoneme::Schwa),
];

/// Phones guessed from loudness alone, for a recording with no timing file: silence (the
/// rest face) where the voice is quiet, then lips closed (M), half open (schwa) and open
/// (aa) as it grows louder, over the recording's own range of loudness. It cannot tell
/// consonants apart or round the lips: it moves a jaw, not a mouth.
pub fn loudness_phones(recording: &Recording) -> Vec<Phone> {
    let hop = ((f64::from(recording.sample_rate) * HOP_SECONDS) as usize).max(1);
    let levels: Vec<f64> = recording
        .samples
        .chunks(hop)
        .map(|c| {
            let power = c.iter().map(|&s| f64::from(s).powi(2)).sum::<f64>() / c.len() as f64;
            // dB of full scale; digital silence sits at the floor, not at minus infinity.
            10.0 * (power.max(1.0) / f64::from(i16::MAX).powi(2)).log10()
        })
        .collect();
    let duration = recording.duration();
    let silence = |start: f64, end: f64| Phone {
        name: String::new(),
        phoneme: Phoneme::Silence,
        start,
        end,
    };
    if levels.is_empty() {
        return vec![silence(0.0, duration)];
    }
    let mut sorted = levels.clone();
    sorted.sort_by(f64::total_cmp);
    let at = |q: f64| sorted[((sorted.len() - 1) as f64 * q) as usize];
    // The quiet floor and loud peak of this recording; a voice 12 dB over the floor at
    // least, so room noise alone never opens the mouth.
    let (floor, peak) = (at(0.1), at(0.95).max(at(0.1) + 12.0));
    let smoothed: Vec<f64> = (0..levels.len())
        .map(|i| {
            let from = i.saturating_sub(SMOOTH_HOPS / 2);
            let to = (i + SMOOTH_HOPS / 2 + 1).min(levels.len());
            levels[from..to].iter().sum::<f64>() / (to - from) as f64
        })
        .collect();
    let band = |db: f64| {
        let x = ((db - floor) / (peak - floor)).clamp(0.0, 1.0);
        BANDS
            .iter()
            .find(|(top, _)| x < *top)
            .map_or(Phoneme::Aa, |(_, p)| *p)
    };
    // Runs of hops in one band, as (phoneme, first hop, hops).
    let mut runs: Vec<(Phoneme, usize, usize)> = Vec::new();
    for (i, &db) in smoothed.iter().enumerate() {
        let p = band(db);
        match runs.last_mut() {
            Some(last) if last.0 == p => last.2 += 1,
            _ => runs.push((p, i, 1)),
        }
    }
    // Too short a run is held by the shape before it (the first by the one after).
    let min_hops = (MIN_SEGMENT_SECONDS / HOP_SECONDS).round() as usize;
    let mut held: Vec<(Phoneme, usize, usize)> = Vec::new();
    for run in runs {
        match held.last_mut() {
            Some(last) if run.2 < min_hops || last.0 == run.0 => last.2 += run.2,
            Some(last) if last.2 < min_hops => {
                *last = (run.0, last.1, last.2 + run.2);
            }
            _ => held.push(run),
        }
    }
    let hop_seconds = hop as f64 / f64::from(recording.sample_rate);
    let mut phones: Vec<Phone> = held
        .iter()
        .map(|&(phoneme, first, hops)| Phone {
            name: phoneme.label().to_owned(),
            phoneme,
            start: first as f64 * hop_seconds,
            end: ((first + hops) as f64 * hop_seconds).min(duration),
        })
        .collect();
    if let Some(last) = phones.last_mut() {
        last.end = duration;
    }
    phones
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tone(rate: u32, seconds: f64, amplitude: f64) -> Vec<i16> {
        (0..(f64::from(rate) * seconds) as usize)
            .map(|i| (amplitude * (i as f64 * 0.05).sin()) as i16)
            .collect()
    }

    #[test]
    fn loudness_rests_in_silence_and_opens_when_loud() {
        let rate = 16000;
        let mut samples = vec![0i16; 8000];
        samples.extend(tone(rate, 0.5, 20000.0));
        samples.extend(vec![0i16; 8000]);
        let phones = loudness_phones(&Recording {
            sample_rate: rate,
            samples,
        });
        let at = |t: f64| {
            phones
                .iter()
                .find(|p| p.start <= t && t < p.end)
                .map(|p| p.phoneme)
        };
        assert_eq!(at(0.2), Some(Phoneme::Silence));
        assert_eq!(at(0.75), Some(Phoneme::Aa));
        assert_eq!(at(1.3), Some(Phoneme::Silence));
        assert!((phones.last().map_or(0.0, |p| p.end) - 1.5).abs() < 1e-9);
        // Seamless, and no shape shorter than the shortest held (the last may be cut).
        for w in phones.windows(2) {
            assert!((w[0].end - w[1].start).abs() < 1e-9);
            assert!(w[0].end - w[0].start >= MIN_SEGMENT_SECONDS - 1e-9);
        }
    }

    #[test]
    fn rates_the_encoder_takes_are_kept() {
        assert_eq!(target_rate(16000), 16000);
        assert_eq!(target_rate(44100), 44100);
        assert_eq!(target_rate(37800), FALLBACK_RATE);
    }
}
