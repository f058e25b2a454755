//! AAC encoder priming in MP4 files: an edit list that tells every player to skip the
//! encoder's delay, which GStreamer 1.22's mp4mux writes into the track as if it were audio.

// avenc_aac (FFmpeg's AAC encoder) emits 1024 samples of priming before the first input
// sample, and timestamps its first packet at the first input sample's time; mp4mux 1.22 has
// no notion of encoder delay (its edit lists only cover late streams and B-frame shifts),
// so without this the decoded voice starts 1024 samples (64 ms at 16 kHz) after the
// picture. The ISO way to say "skip the first N samples" is the audio track's edit list
// (`elst` media_time = N), which FFmpeg, GStreamer's qtdemux and browsers honour. This
// rewrites the `moov` box as it leaves the muxer, so the file on disk (and a recording cut
// short) has it. Nothing of the audio is cut: the priming stays, marked as not to be played.

use gstreamer as gst;
use gstreamer::prelude::*;
use std::sync::atomic::Ordering;

/// The priming of FFmpeg's native AAC encoder (its `initial_padding`), in samples at the
/// track's sample rate, the same at every rate.
const AVENC_AAC_PRIMING: u64 = 1024;

/// Muxers whose `moov` this understands: GStreamer's ISO MP4 / QuickTime muxers.
const MUXERS: [&str; 2] = ["mp4mux", "qtmux"];

/// Installs the edit-list fix on every MP4 muxer of `pipeline` fed by avenc_aac. Pipelines
/// without both are left alone, as are other AAC encoders, whose delay isn't known here.
pub fn compensate(pipeline: &gst::Pipeline) {
    let factory = |e: &gst::Element| e.factory().map(|f| f.name().to_string());
    let elements: Vec<gst::Element> = pipeline.iterate_recurse().into_iter().flatten().collect();
    if !elements
        .iter()
        .any(|e| factory(e).as_deref() == Some("avenc_aac"))
    {
        return;
    }
    for mux in elements
        .iter()
        .filter(|e| factory(e).is_some_and(|f| MUXERS.contains(&f.as_str())))
    {
        // Growing the moov (to add an edit list where the muxer wrote none) shifts every
        // byte after it: safe only in a fragmented file, whose sample offsets count from
        // each fragment; the muxer's rewrite of the moov at the end grows the same, and the
        // fragment index (mfra) it appends is moved by what the moov grew.
        let may_grow = mux.property::<u32>("fragment-duration") > 0;
        let grown = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let Some(src) = mux.static_pad("src") else {
            continue;
        };
        src.add_probe(gst::PadProbeType::BUFFER, move |_, info| {
            if let Some(gst::PadProbeData::Buffer(buffer)) = info.data.as_mut()
                && let Some(kind) = header_box(buffer)
            {
                let patched = buffer.map_readable().ok().and_then(|map| {
                    let data = map.as_slice();
                    if &kind == b"mfra" {
                        shift_fragment_index(data, grown.load(Ordering::Relaxed))
                    } else {
                        let (patched, by) = patch(data, AVENC_AAC_PRIMING, may_grow)?;
                        grown.store(by, Ordering::Relaxed);
                        Some(patched)
                    }
                });
                if let Some(patched) = patched {
                    let mut fixed = gst::Buffer::from_mut_slice(patched);
                    if let Some(b) = fixed.get_mut() {
                        b.set_pts(buffer.pts());
                        b.set_dts(buffer.dts());
                        b.set_offset(buffer.offset());
                        b.set_flags(buffer.flags());
                    }
                    *buffer = fixed;
                }
            }
            gst::PadProbeReturn::Ok
        });
    }
}

/// The type of the box the buffer opens with, if it is a header this module rewrites
/// (`ftyp`, `moov` or `mfra`; the muxer pushes headers as whole boxes): a cheap test
/// before mapping media data.
fn header_box(buffer: &gst::Buffer) -> Option<[u8; 4]> {
    let mut head = [0u8; 8];
    if buffer.size() < head.len() {
        return None;
    }
    buffer.copy_to_slice(0, &mut head).ok()?;
    let kind: [u8; 4] = head[4..].try_into().ok()?;
    [b"ftyp", b"moov", b"mfra"].contains(&&kind).then_some(kind)
}

/// `mfra` with each fragment's offset (in its `tfra` boxes) moved `by` bytes, or None.
fn shift_fragment_index(data: &[u8], by: usize) -> Option<Vec<u8>> {
    if by == 0 {
        return None;
    }
    let mfra = *boxes(data, 0, data.len())?.first()?;
    let mut out = data.to_vec();
    for tfra in boxes(data, mfra.body(), mfra.end())?
        .into_iter()
        .filter(|b| &b.kind == b"tfra")
    {
        // tfra: version, flags, track, field sizes, entry count, then entries of time,
        // moof offset (4 bytes each, or 8 in version 1), and three numbers of 1-4 bytes.
        let body = tfra.body();
        let wide = *data.get(body)? == 1;
        let sizes = u32_at(data, body + 8)?;
        let numbers: usize = (0..3).map(|i| ((sizes >> (2 * i)) & 3) as usize + 1).sum();
        let count = u32_at(data, body + 12)? as usize;
        let word = if wide { 8 } else { 4 };
        let entry = 2 * word + numbers;
        for i in 0..count {
            let at = body + 16 + i * entry + word;
            if wide {
                let moved = u64_at(data, at)?.checked_add(by as u64)?;
                out.get_mut(at..at + 8)?
                    .copy_from_slice(&moved.to_be_bytes());
            } else {
                let moved = u32_at(data, at)?.checked_add(u32::try_from(by).ok()?)?;
                out.get_mut(at..at + 4)?
                    .copy_from_slice(&moved.to_be_bytes());
            }
        }
    }
    Some(out)
}

/// A box: its start, its total size, and its type.
#[derive(Clone, Copy)]
struct Box4 {
    at: usize,
    size: usize,
    kind: [u8; 4],
}

impl Box4 {
    fn body(&self) -> usize {
        self.at + 8
    }
    fn end(&self) -> usize {
        self.at + self.size
    }
}

fn u32_at(d: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_be_bytes(d.get(at..at + 4)?.try_into().ok()?))
}

fn u64_at(d: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_be_bytes(d.get(at..at + 8)?.try_into().ok()?))
}

/// The boxes between `from` and `to`, or None if they don't tile it exactly (not box data).
fn boxes(d: &[u8], from: usize, to: usize) -> Option<Vec<Box4>> {
    let mut out = Vec::new();
    let mut at = from;
    while at < to {
        let size = u32_at(d, at)? as usize;
        let kind: [u8; 4] = d.get(at + 4..at + 8)?.try_into().ok()?;
        if size < 8 || at + size > to {
            return None;
        }
        out.push(Box4 { at, size, kind });
        at += size;
    }
    Some(out)
}

fn child(d: &[u8], parent: Box4, kind: &[u8; 4]) -> Option<Box4> {
    boxes(d, parent.body(), parent.end())?
        .into_iter()
        .find(|b| &b.kind == kind)
}

/// `data` (top-level boxes, one of them `moov`) with each AAC track's edit list moved
/// `priming` samples into the media, and the bytes that added; None when there is nothing
/// to change.
fn patch(data: &[u8], priming: u64, may_grow: bool) -> Option<(Vec<u8>, usize)> {
    let top = boxes(data, 0, data.len())?;
    let moov = *top.iter().find(|b| &b.kind == b"moov")?;
    let mvhd = child(data, moov, b"mvhd")?;
    // mvhd: version, flags, then times of 4 or 8 bytes, then the timescale.
    let movie_scale = u64::from(match data.get(mvhd.body())? {
        1 => u32_at(data, mvhd.body() + 20)?,
        _ => u32_at(data, mvhd.body() + 12)?,
    });
    let fragmented = child(data, moov, b"mvex").is_some();
    let mut out = data.to_vec();
    let mut grown = 0usize;
    let mut changed = false;
    for trak in boxes(data, moov.body(), moov.end())?
        .into_iter()
        .filter(|b| &b.kind == b"trak")
    {
        let Some(track) = aac_track(data, trak) else {
            continue;
        };
        let delay = priming * track.scale / track.rate;
        let delay_movie = priming * movie_scale / track.rate;
        match child(data, trak, b"edts").and_then(|e| child(data, e, b"elst")) {
            Some(elst) => {
                // Rewritten in place: the first edit that plays media (not an empty edit,
                // media_time -1) starts `delay` later and lasts that much less.
                let at = elst.body() + grown;
                if shift_edit(&mut out[at..at + elst.size - 8], delay, delay_movie)? {
                    changed = true;
                }
            }
            None if may_grow && fragmented => {
                // Fragmented: the track's length isn't known yet; a zero segment duration
                // means "to the end of the fragments".
                let tkhd = child(data, trak, b"tkhd")?;
                let mut edts = Vec::with_capacity(36);
                edts.extend_from_slice(&36u32.to_be_bytes());
                edts.extend_from_slice(b"edts");
                edts.extend_from_slice(&28u32.to_be_bytes());
                edts.extend_from_slice(b"elst");
                edts.extend_from_slice(&0u32.to_be_bytes()); // version 0, no flags
                edts.extend_from_slice(&1u32.to_be_bytes()); // one edit
                edts.extend_from_slice(&0u32.to_be_bytes()); // segment duration
                edts.extend_from_slice(&u32::try_from(delay).ok()?.to_be_bytes()); // media time
                edts.extend_from_slice(&0x0001_0000u32.to_be_bytes()); // rate 1.0
                let at = tkhd.end() + grown;
                out.splice(at..at, edts);
                for parent in [trak.at + grown, moov.at] {
                    let size = u32_at(&out, parent)?.checked_add(36)?;
                    out[parent..parent + 4].copy_from_slice(&size.to_be_bytes());
                }
                grown += 36;
                changed = true;
            }
            None => {
                tracing::warn!(
                    "AAC track without an edit list in a file that can't grow: the voice \
                     will play {priming} samples late"
                );
            }
        }
    }
    changed.then_some((out, grown))
}

/// An AAC sound track's media timescale and sample rate.
struct AacTrack {
    scale: u64,
    rate: u64,
}

fn aac_track(d: &[u8], trak: Box4) -> Option<AacTrack> {
    let mdia = child(d, trak, b"mdia")?;
    let hdlr = child(d, mdia, b"hdlr")?;
    // hdlr: version, flags, pre_defined, then the handler type.
    if d.get(hdlr.body() + 8..hdlr.body() + 12)? != b"soun" {
        return None;
    }
    let mdhd = child(d, mdia, b"mdhd")?;
    let scale = u64::from(match d.get(mdhd.body())? {
        1 => u32_at(d, mdhd.body() + 20)?,
        _ => u32_at(d, mdhd.body() + 12)?,
    });
    let stbl = child(d, child(d, mdia, b"minf")?, b"stbl")?;
    let stsd = child(d, stbl, b"stsd")?;
    // stsd: version, flags, entry count, then the first sample entry.
    let entry = stsd.body() + 8;
    if d.get(entry + 4..entry + 8)? != b"mp4a" {
        return None;
    }
    // AudioSampleEntry: 8 header, 6 reserved, 2 data ref, 8 reserved, 2 channels,
    // 2 sample size, 4 reserved, then the rate as 16.16 fixed point.
    let rate = u64::from(u32_at(d, entry + 32)? >> 16);
    (scale > 0 && rate > 0).then_some(AacTrack { scale, rate })
}

/// Moves the first media edit of an `elst` body by `delay` (media timescale), shortening it
/// by `delay_movie` (movie timescale). False if it already starts past the priming.
fn shift_edit(elst: &mut [u8], delay: u64, delay_movie: u64) -> Option<bool> {
    let version = *elst.first()?;
    let count = u32_at(elst, 4)? as usize;
    let (entry, time_at, time_len) = if version == 1 { (20, 8, 8) } else { (12, 4, 4) };
    for i in 0..count {
        let at = 8 + i * entry;
        let (duration, time) = if version == 1 {
            (u64_at(elst, at)?, u64_at(elst, at + time_at)? as i64)
        } else {
            (
                u64::from(u32_at(elst, at)?),
                i64::from(u32_at(elst, at + time_at)? as i32),
            )
        };
        if time < 0 {
            continue;
        }
        if time as u64 >= delay {
            return Some(false);
        }
        let time = time as u64 + delay;
        let duration = duration.saturating_sub(delay_movie);
        if version == 1 {
            elst[at..at + 8].copy_from_slice(&duration.to_be_bytes());
            elst[at + time_at..at + time_at + time_len].copy_from_slice(&time.to_be_bytes());
        } else {
            elst[at..at + 4].copy_from_slice(&u32::try_from(duration).ok()?.to_be_bytes());
            elst[at + time_at..at + time_at + time_len]
                .copy_from_slice(&u32::try_from(time).ok()?.to_be_bytes());
        }
        return Some(true);
    }
    Some(false)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn elst(entries: &[(u32, i32)]) -> Vec<u8> {
        let mut b = vec![0, 0, 0, 0];
        b.extend_from_slice(&(entries.len() as u32).to_be_bytes());
        for &(duration, time) in entries {
            b.extend_from_slice(&duration.to_be_bytes());
            b.extend_from_slice(&time.to_be_bytes());
            b.extend_from_slice(&0x0001_0000u32.to_be_bytes());
        }
        b
    }

    #[test]
    fn the_media_edit_moves_past_the_priming_and_an_empty_edit_stays() {
        // A late track: an empty edit (media time -1), then the media from 0.
        let mut body = elst(&[(500, -1), (4885, 0)]);
        assert_eq!(shift_edit(&mut body, 1024, 160), Some(true));
        assert_eq!(body, elst(&[(500, -1), (4725, 1024)]));
        // Already past the priming: left alone.
        assert_eq!(shift_edit(&mut body, 1024, 160), Some(false));
    }

    #[test]
    fn fragment_offsets_move_with_the_moov() {
        // mfra holding one version-0 tfra with two entries (1-byte numbers) and an mfro.
        let mut tfra = vec![0, 0, 0, 0, 0, 0, 0, 2, 0, 0, 0, 0, 0, 0, 0, 2];
        for (time, offset) in [(0u32, 1400u32), (25_000, 9822)] {
            tfra.extend_from_slice(&time.to_be_bytes());
            tfra.extend_from_slice(&offset.to_be_bytes());
            tfra.extend_from_slice(&[1, 1, 1]);
        }
        let mut mfra = Vec::new();
        let size = 8 + 8 + tfra.len() + 16;
        mfra.extend_from_slice(&(size as u32).to_be_bytes());
        mfra.extend_from_slice(b"mfra");
        mfra.extend_from_slice(&((8 + tfra.len()) as u32).to_be_bytes());
        mfra.extend_from_slice(b"tfra");
        mfra.extend_from_slice(&tfra);
        mfra.extend_from_slice(&16u32.to_be_bytes());
        mfra.extend_from_slice(b"mfro");
        mfra.extend_from_slice(&[0, 0, 0, 0]);
        mfra.extend_from_slice(&(size as u32).to_be_bytes());
        let moved = shift_fragment_index(&mfra, 36).unwrap();
        let offset = |d: &[u8], i: usize| u32_at(d, 16 + 16 + i * 11 + 4).unwrap();
        assert_eq!((offset(&moved, 0), offset(&moved, 1)), (1436, 9858));
        assert_eq!(moved.len(), mfra.len());
        assert!(shift_fragment_index(&mfra, 0).is_none());
    }
}
