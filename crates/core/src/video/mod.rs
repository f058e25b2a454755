//! Reading video files frame by frame with GStreamer: decoded to RGB and handed out in
//! order, for building models from recordings and for measuring against real footage.

use std::path::Path;

use gstreamer as gst;
use gstreamer::prelude::*;
use gstreamer_app as gst_app;
use gstreamer_video as gst_video;
use gstreamer_video::prelude::*;
use image::RgbImage;

use crate::flow::Rect;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("can't read {path}: {reason}")]
    Open { path: String, reason: String },
    #[error("GStreamer can't start: {0}")]
    Init(String),
    #[error(
        "GStreamer element {0} is missing: install the Debian package gstreamer1.0-plugins-base"
    )]
    MissingElement(&'static str),
    #[error("can't decode {path}: {reason}")]
    Decode { path: String, reason: String },
}

/// Initializes GStreamer once for the process.
pub fn init() -> Result<(), Error> {
    gst::init().map_err(|e| Error::Init(e.to_string()))
}

/// The frames of a video file, decoded to RGB, in order. Dropping it stops decoding.
pub struct Frames {
    pipeline: gst::Pipeline,
    sink: gst_app::AppSink,
    path: String,
    index: usize,
    done: bool,
}

impl Frames {
    /// Opens `path` for decoding. Fails if the file is missing or not a video.
    pub fn open(path: &Path) -> Result<Frames, Error> {
        init()?;
        let name = path.display().to_string();
        if !path.is_file() {
            return Err(Error::Open {
                path: name,
                reason: "no such file".into(),
            });
        }
        let make = |factory: &'static str| {
            gst::ElementFactory::make(factory)
                .build()
                .map_err(|_| Error::MissingElement(factory))
        };
        let src = make("filesrc")?;
        src.set_property("location", path.to_str().unwrap_or_default());
        let decode = make("decodebin")?;
        let convert = make("videoconvert")?;
        let sink = gst_app::AppSink::builder()
            .caps(
                &gst_video::VideoCapsBuilder::new()
                    .format(gst_video::VideoFormat::Rgb)
                    .build(),
            )
            .sync(false)
            .max_buffers(4)
            .build();
        let pipeline = gst::Pipeline::new();
        let fail = |reason: String| Error::Decode {
            path: name.clone(),
            reason,
        };
        pipeline
            .add_many([&src, &decode, &convert, sink.upcast_ref()])
            .map_err(|e| fail(e.to_string()))?;
        src.link(&decode).map_err(|e| fail(e.to_string()))?;
        convert.link(&sink).map_err(|e| fail(e.to_string()))?;
        let convert_weak = convert.downgrade();
        decode.connect_pad_added(move |_, pad| {
            let Some(convert) = convert_weak.upgrade() else {
                return;
            };
            let is_video = pad
                .current_caps()
                .and_then(|c| c.structure(0).map(|s| s.name().starts_with("video/")))
                .unwrap_or(false);
            if let Some(sink_pad) = convert.static_pad("sink")
                && is_video
                && !sink_pad.is_linked()
            {
                let _ = pad.link(&sink_pad);
            }
        });
        pipeline
            .set_state(gst::State::Playing)
            .map_err(|e| fail(e.to_string()))?;
        Ok(Frames {
            pipeline,
            sink,
            path: name,
            index: 0,
            done: false,
        })
    }

    fn bus_error(&self) -> Option<String> {
        let bus = self.pipeline.bus()?;
        while let Some(msg) = bus.pop() {
            if let gst::MessageView::Error(err) = msg.view() {
                return Some(err.error().to_string());
            }
        }
        None
    }
}

impl Iterator for Frames {
    type Item = Result<(usize, RgbImage), Error>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        // Wait for a frame, watching the bus: a file that is not a video ends in an error
        // there, never in a sample or an end of stream.
        let sample = loop {
            if let Some(sample) = self
                .sink
                .try_pull_sample(gst::ClockTime::from_mseconds(100))
            {
                break sample;
            }
            if let Some(reason) = self.bus_error() {
                self.done = true;
                return Some(Err(Error::Decode {
                    path: self.path.clone(),
                    reason,
                }));
            }
            if self.sink.is_eos() {
                self.done = true;
                return None;
            }
        };
        let frame = sample_to_rgb(&sample).ok_or_else(|| Error::Decode {
            path: self.path.clone(),
            reason: "a decoded frame could not be read".into(),
        });
        let index = self.index;
        self.index += 1;
        Some(frame.map(|f| (index, f)))
    }
}

impl Drop for Frames {
    fn drop(&mut self) {
        let _ = self.pipeline.set_state(gst::State::Null);
    }
}

fn sample_to_rgb(sample: &gst::Sample) -> Option<RgbImage> {
    let info = gst_video::VideoInfo::from_caps(sample.caps()?).ok()?;
    let buffer = sample.buffer()?;
    let frame = gst_video::VideoFrameRef::from_buffer_ref_readable(buffer, &info).ok()?;
    let (w, h) = (info.width() as usize, info.height() as usize);
    let stride = frame.plane_stride()[0] as usize;
    let data = frame.plane_data(0).ok()?;
    let mut out = Vec::with_capacity(w * h * 3);
    for row in 0..h {
        out.extend_from_slice(data.get(row * stride..row * stride + w * 3)?);
    }
    RgbImage::from_raw(w as u32, h as u32, out)
}

/// Decodes the frames at `indices` (any order, repeats allowed) from `path`, returned in
/// the order asked for. Fails if the video is shorter than the largest index.
pub fn read_frames(path: &Path, indices: &[usize]) -> Result<Vec<RgbImage>, Error> {
    let Some(&last) = indices.iter().max() else {
        return Ok(Vec::new());
    };
    let mut wanted: Vec<(usize, usize)> = indices
        .iter()
        .copied()
        .enumerate()
        .map(|(i, f)| (f, i))
        .collect();
    wanted.sort_unstable();
    let mut out: Vec<Option<RgbImage>> = vec![None; indices.len()];
    let mut next = 0;
    for frame in Frames::open(path)? {
        let (index, image) = frame?;
        while next < wanted.len() && wanted[next].0 == index {
            out[wanted[next].1] = Some(image.clone());
            next += 1;
        }
        if index >= last {
            break;
        }
    }
    let count = out.iter().filter(|f| f.is_some()).count();
    out.into_iter()
        .collect::<Option<Vec<_>>>()
        .ok_or_else(|| Error::Decode {
            path: path.display().to_string(),
            reason: format!(
                "the video has fewer than {} frames ({count} of the wanted frames found)",
                last + 1
            ),
        })
}

/// What a contact sheet shows: frames `start`, `start + every`, … up to `count` of them,
/// cut to `crop` (the whole frame when `None`), scaled by `scale`, in rows of `columns`.
#[derive(Debug, Clone, Copy)]
pub struct SheetLayout {
    pub start: usize,
    pub every: usize,
    pub count: usize,
    pub crop: Option<Rect>,
    pub scale: f32,
    pub columns: usize,
}

/// A contact sheet of a video's frames, each labelled with its number, for a person
/// choosing frames (the visemes of a model, say).
pub fn contact_sheet(path: &Path, layout: &SheetLayout) -> Result<RgbImage, SheetError> {
    let every = layout.every.max(1);
    let start = layout.start;
    let mut thumbs = Vec::with_capacity(layout.count);
    for frame in Frames::open(path)? {
        let (index, image) = frame?;
        if index >= start && (index - start).is_multiple_of(every) {
            let image = match layout.crop {
                Some(r) => {
                    if r.x1 > image.width() as usize || r.y1 > image.height() as usize {
                        return Err(SheetError::Crop {
                            x: r.x0,
                            y: r.y0,
                            w: r.width(),
                            h: r.height(),
                            frame_w: image.width(),
                            frame_h: image.height(),
                        });
                    }
                    image::imageops::crop_imm(
                        &image,
                        r.x0 as u32,
                        r.y0 as u32,
                        r.width() as u32,
                        r.height() as u32,
                    )
                    .to_image()
                }
                None => image,
            };
            let (w, h) = (
                ((image.width() as f32 * layout.scale).round() as u32).max(1),
                ((image.height() as f32 * layout.scale).round() as u32).max(1),
            );
            thumbs.push((
                index,
                image::imageops::resize(&image, w, h, image::imageops::FilterType::Triangle),
            ));
        }
        if thumbs.len() == layout.count {
            break;
        }
    }
    let Some((_, first)) = thumbs.first() else {
        return Err(SheetError::Empty(path.display().to_string(), start));
    };
    let (tw, th) = first.dimensions();
    let font = crate::label::font()?;
    let columns = layout.columns.clamp(1, thumbs.len()) as u32;
    let rows = (thumbs.len() as u32).div_ceil(columns);
    let label = (th / 8).max(14);
    let gap = 4;
    let mut sheet = RgbImage::from_pixel(
        columns * (tw + gap) + gap,
        rows * (th + label + gap) + gap,
        image::Rgb([245, 245, 240]),
    );
    for (i, (index, thumb)) in thumbs.iter().enumerate() {
        let (col, row) = (i as u32 % columns, i as u32 / columns);
        let (x, y) = (gap + col * (tw + gap), gap + row * (th + label + gap));
        image::imageops::overlay(&mut sheet, thumb, i64::from(x), i64::from(y));
        crate::label::draw_text(
            &mut sheet,
            &font,
            label as f32 * 0.9,
            x as f32 + 2.0,
            (y + th) as f32,
            [20, 20, 20],
            &index.to_string(),
        );
    }
    Ok(sheet)
}

#[derive(Debug, thiserror::Error)]
pub enum SheetError {
    #[error(transparent)]
    Video(#[from] Error),
    #[error(transparent)]
    Font(#[from] crate::label::FontError),
    #[error("{0} has no frame {1}")]
    Empty(String, usize),
    #[error("the crop {w}×{h} at ({x}, {y}) reaches outside the {frame_w}×{frame_h} frame")]
    Crop {
        x: usize,
        y: usize,
        w: usize,
        h: usize,
        frame_w: u32,
        frame_h: u32,
    },
}
