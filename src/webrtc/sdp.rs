//! What an offer asks for, read before anything is built for it: whether it is an offer at
//! all, whether it asks for more than one viewer is given, and which of its payload types
//! carry the stream's two codecs (H.264 in packetization mode 1, Opus).

use gstreamer as gst;
use gstreamer_sdp as gst_sdp;

/// The kind of media a section carries, as the stream has them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Video,
    Audio,
}

impl Kind {
    pub fn name(self) -> &'static str {
        match self {
            Kind::Video => "video",
            Kind::Audio => "audio",
        }
    }

    fn encoding(self) -> &'static str {
        match self {
            Kind::Video => "H264",
            Kind::Audio => "opus",
        }
    }
}

/// One section of a session: its place among the offer's m-lines, and the RTP caps its
/// codec goes out with, as webrtcbin takes them for `codec-preferences`: the codec and its
/// payload type only. The rest (the profile and level, the SPS and PPS) are the
/// payloader's, from the stream; in an answer webrtcbin adds what the offer gave.
#[derive(Debug, Clone)]
pub struct Section {
    pub mline: u32,
    pub kind: Kind,
    pub pt: u32,
    pub caps: gst::Caps,
}

/// The sections of the stream's own offer (as a WHIP client sends it) of `kinds`: H.264
/// with picture-loss feedback on payload type 96, Opus on 111.
pub fn own_sections(kinds: &[Kind]) -> Vec<Section> {
    kinds
        .iter()
        .enumerate()
        .map(|(mline, &kind)| {
            let pt = match kind {
                Kind::Video => 96,
                Kind::Audio => 111,
            };
            Section {
                mline: mline as u32,
                kind,
                pt,
                caps: caps(kind, pt),
            }
        })
        .collect()
}

/// The caps of `kind` sent as payload type `pt`.
fn caps(kind: Kind, pt: u32) -> gst::Caps {
    let mut s = gst::Structure::builder("application/x-rtp")
        .field("media", kind.name())
        .field("payload", pt as i32);
    s = match kind {
        Kind::Video => s
            .field("clock-rate", 90_000i32)
            .field("encoding-name", "H264")
            .field("packetization-mode", "1")
            .field("rtcp-fb-nack-pli", true)
            .field("rtcp-fb-ccm-fir", true),
        Kind::Audio => s
            .field("clock-rate", 48_000i32)
            .field("encoding-name", "OPUS")
            .field("encoding-params", "2"),
    };
    gst::Caps::builder_full().structure(s.build()).build()
}

/// Why `sdp` is not an offer at all, if it isn't.
pub fn malformed(sdp: &gst_sdp::SDPMessageRef) -> Option<String> {
    if sdp.version() != Some("0") {
        return Some("it does not begin with v=0".into());
    }
    if sdp.medias_len() == 0 {
        return Some("it has no media (m=) line".into());
    }
    None
}

/// The most sections of each kind an offer may have: one stream of video and one of audio
/// are what a viewer is sent (and a data channel, which some players add). Each section
/// costs a transceiver: a 60 KB offer of 270 sections once took 800 threads.
const MOST_SECTIONS: usize = 1;
/// The most ICE candidates an offer may carry in all: a browser offers a few per interface.
const MOST_CANDIDATES: usize = 64;

/// Why `sdp` asks for more than one viewer is given, if it does.
pub fn oversized(sdp: &gst_sdp::SDPMessageRef) -> Option<String> {
    let mut counts = [("video", 0), ("audio", 0), ("application", 0)];
    let mut candidates = 0;
    for media in sdp.medias() {
        let kind = media.media().unwrap_or("");
        match counts.iter_mut().find(|(k, _)| *k == kind) {
            Some((_, n)) => *n += 1,
            None => {
                let shown = miketalk_core::input::truncated(kind, 20);
                return Some(format!(
                    "a section of media {shown:?}, which this stream has not"
                ));
            }
        }
        candidates += media
            .attributes()
            .filter(|a| a.key() == "candidate")
            .count();
    }
    if let Some((kind, n)) = counts.iter().find(|(_, n)| *n > MOST_SECTIONS) {
        return Some(format!(
            "{n} {kind} sections, where a viewer takes {MOST_SECTIONS}"
        ));
    }
    (candidates > MOST_CANDIDATES)
        .then(|| format!("{candidates} ICE candidates, more than the {MOST_CANDIDATES} taken"))
}

/// The sections that answer `sdp`'s video and audio, each on the payload type the offer
/// gave the stream's codec; or why it can't be answered: each of its video and audio
/// sections must offer the codec (H.264 in packetization mode 1, the mode that splits a
/// frame over packets).
pub fn answer_sections(sdp: &gst_sdp::SDPMessageRef) -> Result<Vec<Section>, String> {
    let mut sections = Vec::new();
    for (mline, media) in sdp.medias().enumerate() {
        let kind = match media.media() {
            Some("video") => Kind::Video,
            Some("audio") => Kind::Audio,
            _ => continue,
        };
        let offered = payloads(media, kind.encoding());
        if offered.is_empty() {
            return Err(format!(
                "its {} does not offer {}",
                kind.name(),
                kind.encoding()
            ));
        }
        let chosen = match kind {
            Kind::Audio => offered.into_iter().next(),
            Kind::Video => {
                let modes: Vec<_> = offered
                    .into_iter()
                    .filter(|(_, fmtp)| param(fmtp, "packetization-mode") == Some("1"))
                    .collect();
                // Constrained Baseline is what is sent; Baseline decoders decode it, and
                // so does every decoder of a higher profile.
                let profile = |(_, fmtp): &&(u32, Vec<(String, String)>)| {
                    param(fmtp, "profile-level-id").map(str::to_ascii_lowercase)
                };
                modes
                    .iter()
                    .find(|p| profile(p).is_some_and(|id| id.starts_with("42e0")))
                    .or_else(|| modes.iter().find(|p| profile(p).is_some_and(|id| id.starts_with("42"))))
                    .or_else(|| modes.first())
                    .cloned()
                    .ok_or_else(|| {
                        "its video offers H264 only in packetization mode 0, which this stream does not send".to_owned()
                    })
                    .map(Some)?
            }
        };
        let Some((pt, _)) = chosen else { continue };
        sections.push(Section {
            mline: mline as u32,
            kind,
            pt,
            caps: caps(kind, pt),
        });
    }
    if sections.is_empty() {
        return Err("it asks for neither video nor audio".into());
    }
    Ok(sections)
}

/// The payload types `media` maps to `encoding`, in its order of preference, each with its
/// format parameters.
fn payloads(media: &gst_sdp::SDPMediaRef, encoding: &str) -> Vec<(u32, Vec<(String, String)>)> {
    let rtpmaps = media.attributes().filter(|a| a.key() == "rtpmap");
    let mut named: Vec<u32> = rtpmaps
        .filter_map(|a| {
            let mut words = a.value()?.split_whitespace();
            // RTP has seven bits for it.
            let pt = words.next()?.parse().ok().filter(|pt| *pt <= 127)?;
            let name = words.next()?.split('/').next()?;
            name.eq_ignore_ascii_case(encoding).then_some(pt)
        })
        .collect();
    let order: Vec<u32> = media.formats().filter_map(|f| f.parse().ok()).collect();
    named.sort_by_key(|pt| order.iter().position(|o| o == pt).unwrap_or(usize::MAX));
    named
        .into_iter()
        .map(|pt| {
            let fmtp = media
                .attributes()
                .filter(|a| a.key() == "fmtp")
                .filter_map(|a| a.value())
                .filter_map(|v| v.split_once(' '))
                .find(|(p, _)| p.parse() == Ok(pt))
                .map(|(_, params)| {
                    params
                        .split(';')
                        .filter_map(|kv| kv.trim().split_once('='))
                        .map(|(k, v)| (k.trim().to_owned(), v.trim().to_owned()))
                        .collect()
                })
                .unwrap_or_default();
            (pt, fmtp)
        })
        .collect()
}

fn param<'a>(fmtp: &'a [(String, String)], key: &str) -> Option<&'a str> {
    fmtp.iter()
        .find(|(k, _)| k.eq_ignore_ascii_case(key))
        .map(|(_, v)| v.as_str())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> gst_sdp::SDPMessage {
        gst_sdp::SDPMessage::parse_buffer(text.as_bytes()).unwrap()
    }

    const HEAD: &str = "v=0\r\no=- 1 2 IN IP4 127.0.0.1\r\ns=-\r\nt=0 0\r\n";

    fn refusal(text: &str) -> Option<String> {
        answer_sections(&parse(text)).err()
    }

    #[test]
    fn offers_without_h264_or_opus_are_refused_with_what_they_lack() {
        gst::init().unwrap();
        let both = format!(
            "{HEAD}m=video 9 UDP/TLS/RTP/SAVPF 96 102\r\na=rtpmap:96 VP8/90000\r\na=rtpmap:102 H264/90000\r\n\
             a=fmtp:102 packetization-mode=1;profile-level-id=42e01f\r\n\
             m=audio 9 UDP/TLS/RTP/SAVPF 111\r\na=rtpmap:111 opus/48000/2\r\n"
        );
        assert_eq!(refusal(&both), None);
        let vp8 = format!("{HEAD}m=video 9 UDP/TLS/RTP/SAVPF 96\r\na=rtpmap:96 VP8/90000\r\n");
        assert_eq!(
            refusal(&vp8).as_deref(),
            Some("its video does not offer H264")
        );
        let mode0 = format!(
            "{HEAD}m=video 9 UDP/TLS/RTP/SAVPF 97\r\na=rtpmap:97 H264/90000\r\n\
             a=fmtp:97 packetization-mode=0;profile-level-id=42e01f\r\n"
        );
        assert!(refusal(&mode0).unwrap().contains("packetization mode 0"));
        let pcmu = format!("{HEAD}m=audio 9 UDP/TLS/RTP/SAVPF 0\r\na=rtpmap:0 PCMU/8000\r\n");
        assert_eq!(
            refusal(&pcmu).as_deref(),
            Some("its audio does not offer opus")
        );
        let data = format!("{HEAD}m=application 9 UDP/DTLS/SCTP webrtc-datachannel\r\n");
        assert_eq!(
            refusal(&data).as_deref(),
            Some("it asks for neither video nor audio")
        );
    }

    #[test]
    fn the_answer_takes_the_offers_constrained_baseline_payload_type_and_its_opus() {
        gst::init().unwrap();
        // As Chromium offers: High and Baseline before Constrained Baseline, mode 0 twins.
        let offer = format!(
            "{HEAD}m=audio 9 UDP/TLS/RTP/SAVPF 111 0\r\na=rtpmap:111 opus/48000/2\r\n\
             a=fmtp:111 minptime=10;useinbandfec=1\r\na=rtpmap:0 PCMU/8000\r\n\
             m=video 9 UDP/TLS/RTP/SAVPF 100 102 104 106\r\n\
             a=rtpmap:100 H264/90000\r\na=fmtp:100 packetization-mode=1;profile-level-id=64001f\r\n\
             a=rtpmap:102 H264/90000\r\na=fmtp:102 packetization-mode=1;profile-level-id=42001f\r\n\
             a=rtpmap:104 H264/90000\r\na=fmtp:104 packetization-mode=0;profile-level-id=42e01f\r\n\
             a=rtpmap:106 H264/90000\r\na=fmtp:106 level-asymmetry-allowed=1;packetization-mode=1;profile-level-id=42e01f\r\n"
        );
        let sections = answer_sections(&parse(&offer)).unwrap();
        let chosen: Vec<_> = sections.iter().map(|s| (s.mline, s.kind, s.pt)).collect();
        assert_eq!(chosen, [(0, Kind::Audio, 111), (1, Kind::Video, 106)]);
        let video = sections[1].caps.structure(0).unwrap();
        assert_eq!(video.get::<i32>("payload").unwrap(), 106);
        assert_eq!(video.get::<&str>("packetization-mode").unwrap(), "1");
        assert_eq!(video.get::<&str>("encoding-name").unwrap(), "H264");
    }

    #[test]
    fn a_payload_type_beyond_rtps_seven_bits_is_not_taken() {
        gst::init().unwrap();
        let offer = format!(
            "{HEAD}m=video 9 UDP/TLS/RTP/SAVPF 200\r\na=rtpmap:200 H264/90000\r\n\
             a=fmtp:200 packetization-mode=1\r\n"
        );
        assert_eq!(
            refusal(&offer).as_deref(),
            Some("its video does not offer H264")
        );
    }

    #[test]
    fn offers_of_many_sections_or_candidates_are_refused() {
        gst::init().unwrap();
        let video = "m=video 9 UDP/TLS/RTP/SAVPF 102\r\na=rtpmap:102 H264/90000\r\n";
        let audio = "m=audio 9 UDP/TLS/RTP/SAVPF 111\r\na=rtpmap:111 opus/48000/2\r\n";
        let one_each = format!("{HEAD}{video}{audio}");
        assert_eq!(oversized(&parse(&one_each)), None);
        let many = format!("{HEAD}{}", [video, audio].repeat(135).concat());
        assert_eq!(
            oversized(&parse(&many)).as_deref(),
            Some("135 video sections, where a viewer takes 1")
        );
        let text = format!("{HEAD}m=text 9 RTP/AVP 0\r\n");
        assert_eq!(
            oversized(&parse(&text)).as_deref(),
            Some("a section of media \"text\", which this stream has not")
        );
        let candidate = "a=candidate:1 1 udp 2122260223 127.0.0.1 5000 typ host\r\n";
        let crowded = format!("{HEAD}{video}{}{audio}", candidate.repeat(65));
        assert_eq!(
            oversized(&parse(&crowded)).as_deref(),
            Some("65 ICE candidates, more than the 64 taken")
        );
    }

    #[test]
    fn what_is_not_sdp_is_malformed() {
        gst::init().unwrap();
        for text in ["", "hello", "{\"sdp\": 1}", HEAD] {
            let sdp = gst_sdp::SDPMessage::parse_buffer(text.as_bytes());
            assert!(
                sdp.map_or(true, |s| malformed(&s).is_some()),
                "{text:?} passed as an offer"
            );
        }
    }
}
