//! Media into buffers: a video pad's pool and its I420 conversion, and the timestamps of
//! frames and samples.

use gstreamer as gst;
use gstreamer::glib;
use gstreamer::prelude::*;
use gstreamer_video as gst_video;

use miketalk_core::frame::{Media, Timebase};

/// What turns pictures into a video pad's buffers: their layout, a pool of buffers
/// reused as downstream lets them go, and the I420 conversion, which keeps the last
/// picture, and draws the head where it goes.
pub struct VideoOut {
    pub info: gst_video::VideoInfo,
    pool: gst::BufferPool,
    i420: miketalk_core::color::I420Stream,
    /// Draws the head of RGB frames.
    head: miketalk_core::life::warp::Warper,
}

impl VideoOut {
    /// Buffers for `info`, negotiated as `caps`.
    pub fn new(info: gst_video::VideoInfo, caps: &gst::Caps) -> Result<VideoOut, glib::BoolError> {
        let pool = gst_video::VideoBufferPool::new().upcast::<gst::BufferPool>();
        let mut config = pool.config();
        config.set_params(Some(caps), info.size() as u32, 2, 0);
        pool.set_config(config)?;
        pool.set_active(true)?;
        Ok(VideoOut {
            info,
            pool,
            i420: miketalk_core::color::I420Stream::new(),
            head: miketalk_core::life::warp::Warper::new(),
        })
    }
}

impl Drop for VideoOut {
    fn drop(&mut self) {
        // Buffers still downstream are freed as they come back.
        let _ = self.pool.set_active(false);
    }
}

/// The buffer of `media`: a frame (RGB, or I420 converted here, laid out as `video` says,
/// its head drawn) or samples (S16LE mono), timestamped from its frame index or sample offset in
/// `timebase`, the one time rule of the elements.
pub fn buffer(
    media: Media,
    video: Option<&mut VideoOut>,
    timebase: Timebase,
) -> Result<gst::Buffer, gst::FlowError> {
    let at = |ns: Option<u64>| {
        ns.map(gst::ClockTime::from_nseconds)
            .ok_or(gst::FlowError::Error)
    };
    match media {
        Media::Video { index, rgb, head } => {
            let out = video.ok_or(gst::FlowError::NotNegotiated)?;
            let info = &out.info;
            let (pts, next) = (
                at(timebase.frame_ns(index))?,
                at(timebase.frame_ns(index + 1))?,
            );
            let mut buffer = out.pool.acquire_buffer(None)?;
            {
                let buffer = buffer.get_mut().ok_or(gst::FlowError::Error)?;
                buffer.set_pts(pts);
                buffer.set_duration(next - pts);
                let mut map = buffer.map_writable().map_err(|_| gst::FlowError::Error)?;
                let (width, height) = (info.width() as usize, info.height() as usize);
                match info.format() {
                    gst_video::VideoFormat::I420 => {
                        let at = |i: usize| info.offset()[i];
                        let stride = |i: usize| info.stride()[i] as usize;
                        let planes = miketalk_core::color::Planes {
                            offsets: [at(0), at(1), at(2)],
                            strides: [stride(0), stride(1), stride(2)],
                        };
                        out.i420
                            .convert(rgb, head.as_ref(), width, height, planes, &mut map);
                    }
                    _ => {
                        let mut rgb = rgb;
                        if let Some(head) = &head {
                            out.head.rgb(head, &mut rgb);
                        }
                        // GStreamer's RGB rows are padded to 4 bytes; the renderer's
                        // are not.
                        let stride = info.stride()[0] as usize;
                        let row = width * 3;
                        for (dst, src) in map.chunks_exact_mut(stride).zip(rgb.chunks_exact(row)) {
                            dst[..row].copy_from_slice(src);
                        }
                    }
                }
            }
            Ok(buffer)
        }
        Media::Audio { offset, samples } => {
            let n = samples.len() as u64;
            let (pts, end) = (
                at(timebase.sample_ns(offset))?,
                at(timebase.sample_ns(offset + n))?,
            );
            let bytes: Vec<u8> = samples.iter().flat_map(|s| s.to_le_bytes()).collect();
            let mut buffer = gst::Buffer::from_mut_slice(bytes);
            {
                let buffer = buffer.get_mut().ok_or(gst::FlowError::Error)?;
                buffer.set_pts(pts);
                buffer.set_duration(end - pts);
                buffer.set_offset(offset);
                buffer.set_offset_end(offset + n);
            }
            Ok(buffer)
        }
    }
}
