//! Shared by the integration tests: the FG-NET clip's frames and a seeded random source.

#![allow(dead_code)]

pub mod browser;
pub mod netns;
pub mod served;
pub mod video;

use std::path::PathBuf;
use std::sync::OnceLock;

use image::RgbImage;

/// The FG-NET talking-face clip, which `scripts/setup.sh` fetches. A test that needs it
/// fails, loudly, when it is missing: it is part of the set-up, not optional.
pub fn franck_clip() -> PathBuf {
    let path = miketalk_core::paths::franck_clip();
    assert!(
        path.is_file(),
        "{} is missing: run scripts/setup.sh (it fetches the FG-NET clip)",
        path.display()
    );
    path
}

/// Frames of the clip, decoded once per test binary.
pub fn franck_frames(indices: &[usize]) -> Vec<RgbImage> {
    static CACHE: OnceLock<std::sync::Mutex<Vec<(usize, RgbImage)>>> = OnceLock::new();
    let cache = CACHE.get_or_init(Default::default);
    let mut cache = cache.lock().unwrap();
    let missing: Vec<usize> = indices
        .iter()
        .copied()
        .filter(|i| !cache.iter().any(|(j, _)| j == i))
        .collect();
    if !missing.is_empty() {
        let frames =
            miketalk_core::video::read_frames(&franck_clip(), &missing).expect("the clip decodes");
        cache.extend(missing.into_iter().zip(frames));
    }
    indices
        .iter()
        .map(|i| cache.iter().find(|(j, _)| j == i).unwrap().1.clone())
        .collect()
}

/// A small deterministic random source (xorshift64*), so test inputs are reproducible.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed.max(1))
    }

    /// Uniform in [0, 1).
    pub fn next(&mut self) -> f32 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 40) as f32) / (1u64 << 24) as f32
    }

    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.next()
    }
}

/// The pixels that change between two frames: luma differs by more than 4 % after a
/// light blur. Quality is measured there, where a morph can be told from a dissolve.
pub fn moving_mask(a: &RgbImage, b: &RgbImage) -> Vec<bool> {
    use miketalk_core::flow::Plane;
    let (la, lb) = (Plane::luma(a).blur(1.0), Plane::luma(b).blur(1.0));
    la.data
        .iter()
        .zip(&lb.data)
        .map(|(x, y)| (x - y).abs() > 0.04)
        .collect()
}

/// PSNR in dB over the masked pixels, all three channels.
pub fn psnr_masked(a: &RgbImage, b: &RgbImage, mask: &[bool]) -> f64 {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for ((pa, pb), &m) in a.pixels().zip(b.pixels()).zip(mask) {
        if m {
            for c in 0..3 {
                sum += (f64::from(pa[c]) - f64::from(pb[c])).powi(2);
            }
            n += 3;
        }
    }
    10.0 * (255.0f64 * 255.0 / (sum / n.max(1) as f64).max(1e-10)).log10()
}

/// Mean SSIM (Wang et al., Gaussian window σ = 1.5, on luma) over the masked pixels.
pub fn ssim_masked(a: &RgbImage, b: &RgbImage, mask: &[bool]) -> f64 {
    use miketalk_core::flow::Plane;
    let (x, y) = (Plane::luma(a), Plane::luma(b));
    let product = |p: &Plane, q: &Plane| Plane {
        width: p.width,
        height: p.height,
        data: p.data.iter().zip(&q.data).map(|(s, t)| s * t).collect(),
    };
    let (mx, my) = (x.blur(1.5), y.blur(1.5));
    let (sxx, syy, sxy) = (
        product(&x, &x).blur(1.5),
        product(&y, &y).blur(1.5),
        product(&x, &y).blur(1.5),
    );
    let (c1, c2) = (0.01f64.powi(2), 0.03f64.powi(2));
    let (mut sum, mut n) = (0.0, 0usize);
    for (i, _) in mask.iter().enumerate().filter(|(_, m)| **m) {
        let (ux, uy) = (f64::from(mx.data[i]), f64::from(my.data[i]));
        let vx = f64::from(sxx.data[i]) - ux * ux;
        let vy = f64::from(syy.data[i]) - uy * uy;
        let cxy = f64::from(sxy.data[i]) - ux * uy;
        sum +=
            ((2.0 * ux * uy + c1) * (2.0 * cxy + c2)) / ((ux * ux + uy * uy + c1) * (vx + vy + c2));
        n += 1;
    }
    sum / n.max(1) as f64
}

/// A smooth field: a sum of Gaussian bumps plus a gentle zoom about a random centre,
/// scaled so that its largest displacement is `max` pixels.
pub fn smooth_field(w: usize, h: usize, max: f32, rng: &mut Rng) -> miketalk_core::flow::Flow {
    let mut field = miketalk_core::flow::Flow::zero(w, h);
    let bumps: Vec<[f32; 5]> = (0..4)
        .map(|_| {
            let angle = rng.range(0.0, std::f32::consts::TAU);
            [
                rng.range(0.0, w as f32),
                rng.range(0.0, h as f32),
                rng.range(35.0, 80.0),
                angle.cos(),
                angle.sin(),
            ]
        })
        .collect();
    let (zx, zy, zoom) = (
        rng.range(0.3, 0.7) * w as f32,
        rng.range(0.3, 0.7) * h as f32,
        rng.range(-0.03, 0.03),
    );
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let (fx, fy) = (x as f32, y as f32);
            let (mut u, mut v) = (zoom * (fx - zx), zoom * (fy - zy));
            for [cx, cy, s, dx, dy] in &bumps {
                let g = (-((fx - cx).powi(2) + (fy - cy).powi(2)) / (2.0 * s * s)).exp();
                u += g * dx * max;
                v += g * dy * max;
            }
            field.u[i] = u;
            field.v[i] = v;
        }
    }
    let peak = field.max_magnitude();
    for i in 0..w * h {
        field.u[i] *= max / peak;
        field.v[i] *= max / peak;
    }
    field
}

/// B(x) = A(x + G(x)): the flow from B to A is then G itself.
pub fn warp_back(
    a: &miketalk_core::flow::Plane,
    g: &miketalk_core::flow::Flow,
) -> miketalk_core::flow::Plane {
    let mut b = miketalk_core::flow::Plane::new(a.width, a.height);
    for y in 0..a.height {
        for x in 0..a.width {
            let i = y * a.width + x;
            b.data[i] = a.bicubic(x as f32 + g.u[i], y as f32 + g.v[i]);
        }
    }
    b
}

/// Mean end-point error and the share of pixels over 1 px, away from the borders (and
/// from pixels whose match lies outside the image).
pub fn endpoint_error(
    estimate: &miketalk_core::flow::Flow,
    truth: &miketalk_core::flow::Flow,
    margin: usize,
) -> (f64, f64) {
    let (w, h) = (truth.width, truth.height);
    let (mut sum, mut over, mut n) = (0.0f64, 0usize, 0usize);
    for y in margin..h - margin {
        for x in margin..w - margin {
            let i = y * w + x;
            let (tx, ty) = (x as f32 + truth.u[i], y as f32 + truth.v[i]);
            if tx < margin as f32
                || ty < margin as f32
                || tx > (w - margin) as f32
                || ty > (h - margin) as f32
            {
                continue;
            }
            let e = ((estimate.u[i] - truth.u[i]).powi(2) + (estimate.v[i] - truth.v[i]).powi(2))
                .sqrt();
            sum += f64::from(e);
            over += usize::from(e > 1.0);
            n += 1;
        }
    }
    (sum / n as f64, over as f64 / n as f64)
}

/// A GStreamer receiver of H.264 over RTP on loopback `port`, playing, and the count of
/// the frames it has decoded.
pub fn rtp_receiver(port: u16) -> (gstreamer::Pipeline, std::sync::Arc<std::sync::Mutex<u64>>) {
    use gstreamer::prelude::*;
    gstreamer::init().unwrap();
    let receiver = gstreamer::parse::launch(&format!(
        "udpsrc address=127.0.0.1 port={port} caps=\"application/x-rtp,media=video,encoding-name=H264,payload=96,clock-rate=90000\" \
         ! rtpjitterbuffer ! rtph264depay ! h264parse ! avdec_h264 ! fakesink name=v signal-handoffs=true sync=false"
    ))
    .unwrap()
    .downcast::<gstreamer::Pipeline>()
    .unwrap();
    let decoded = std::sync::Arc::new(std::sync::Mutex::new(0u64));
    let d = std::sync::Arc::clone(&decoded);
    receiver
        .by_name("v")
        .unwrap()
        .connect("handoff", false, move |_| {
            *d.lock().unwrap() += 1;
            None
        });
    receiver.set_state(gstreamer::State::Playing).unwrap();
    (receiver, decoded)
}

/// A UDP port free on loopback (bound, then released).
pub fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The placeholder face at 120×96, drawn, built and saved once per test binary: a real
/// model, small enough to build in seconds. It lives in cargo's temporary folder for
/// tests, in a folder of the binary's own that each run empties first (a static is never
/// dropped, so a TempDir would be left behind by every run).
pub fn small_model() -> (
    &'static miketalk_core::model::FaceModel,
    &'static std::path::Path,
) {
    use miketalk_core::model::{self, FaceModel, placeholder::Recipe};
    static MODEL: OnceLock<(FaceModel, PathBuf)> = OnceLock::new();
    let (m, p) = MODEL.get_or_init(|| {
        let binary = std::env::current_exe().unwrap();
        let mut name = binary.file_stem().unwrap().to_string_lossy().into_owned();
        // Tests run again in a namespace (netns), each a process of its own, two at a
        // time, share a folder apart from the run that started them (emptying that one
        // would take the model from its other tests): the first builds it, under a lock,
        // and the others of the same run load it.
        let run = std::env::var(netns::INSIDE).ok();
        if run.is_some() {
            name.push_str("-netns");
        }
        let root = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("small-model");
        std::fs::create_dir_all(&root).unwrap();
        let dir = root.join(&name);
        let path = dir.join("small.mtm");
        let stamp = dir.join("built-for");
        let _lock = run.as_ref().map(|_| {
            let file = std::fs::File::create(root.join(format!("{name}.lock"))).unwrap();
            use std::os::fd::AsRawFd;
            // SAFETY: flock on a descriptor this process holds open.
            assert_eq!(unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX) }, 0);
            file
        });
        if let Some(run) = &run
            && std::fs::read_to_string(&stamp).ok().as_deref() == Some(run.as_str())
        {
            return (FaceModel::load(&path).unwrap(), path);
        }
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut recipe = Recipe::parse(model::placeholder::RECIPE, "recipe").unwrap();
        (recipe.width, recipe.height) = (120, 96);
        let manifest = recipe.draw_into(&dir.join("faces")).unwrap();
        let built = model::build(&manifest, &|_, _| {}).unwrap();
        built.save(&path).unwrap();
        if let Some(run) = &run {
            std::fs::write(&stamp, run).unwrap();
        }
        (built, path)
    });
    (m, p)
}

/// The small model's path, as an element's `model` property takes it.
pub fn small_model_path() -> String {
    small_model().1.display().to_string()
}

/// Runs `f` on its own thread and fails the test if it takes longer than `deadline`: a
/// hang fails, it does not stall the suite.
pub fn within<T: Send + 'static>(
    deadline: std::time::Duration,
    what: &str,
    f: impl FnOnce() -> T + Send + 'static,
) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(deadline)
        .unwrap_or_else(|_| panic!("{what} took longer than {deadline:?}: it hangs"))
}

/// Runs the miketalk binary with `args`, its data folder `data`.
pub fn run(args: &[&str], data: &std::path::Path) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_miketalk"))
        .args(args)
        .env("MIKETALK_DATA", data)
        .output()
        .unwrap()
}

/// The standard output of a run that must have succeeded.
pub fn ok(o: &std::process::Output) -> String {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout.clone()).unwrap()
}

/// A run refused as bad input: exit code 2 and one line on stderr saying `expected`.
pub fn fails_with(o: &std::process::Output, expected: &str) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err:?}");
    assert!(err.contains(expected), "expected {expected:?} in {err:?}");
}

/// The file's audio as ffmpeg plays it, mono at `rate`, from the file's time 0 (where the
/// first video frame is). -copyts keeps the file's own timeline (ffmpeg otherwise moves
/// the earliest packet to 0, and in a fragmented file that is the encoder's priming, which
/// the edit list puts before 0); aresample's first_pts=0 lays the decoded samples on that
/// timeline from 0, trimming what plays before it and padding a late start with silence.
pub fn ffmpeg_audio(path: &std::path::Path, rate: u32) -> Vec<i16> {
    let out = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-nostdin", "-copyts", "-i"])
        .arg(path)
        .args([
            "-af",
            "aresample=async=1:first_pts=0",
            "-f",
            "s16le",
            "-ac",
            "1",
        ])
        .args(["-ar", &rate.to_string(), "-"])
        .output()
        .expect("ffmpeg (scripts/setup.sh installs it)");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
        .chunks_exact(2)
        .map(|b| i16::from_le_bytes([b[0], b[1]]))
        .collect()
}

/// Where `reference` sits in `decoded`: the lag within ±`max_lag` samples (positive: the
/// decoded is late) with the best normalized correlation, and that correlation. A strong
/// peak is the control: a silent, garbled or foreign track has none.
pub fn align(reference: &[i16], decoded: &[i16], max_lag: i64) -> (i64, f64) {
    let mut best = (0, f64::MIN);
    for lag in -max_lag..=max_lag {
        let (mut rd, mut rr, mut dd) = (0.0, 0.0, 0.0);
        for (i, &x) in reference.iter().enumerate() {
            let j = i as i64 + lag;
            if j < 0 || j >= decoded.len() as i64 {
                continue;
            }
            let (x, y) = (f64::from(x), f64::from(decoded[j as usize]));
            rd += x * y;
            rr += x * x;
            dd += y * y;
        }
        let c = rd / (rr * dd).sqrt().max(1.0);
        if c > best.1 {
            best = (lag, c);
        }
    }
    best
}

/// Writes `samples` to `path` as a mono 16-bit WAV at `rate`.
pub fn write_wav(path: &std::path::Path, rate: u32, samples: impl IntoIterator<Item = i16>) {
    let spec = hound::WavSpec {
        channels: 1,
        sample_rate: rate,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    let mut w = hound::WavWriter::create(path, spec).unwrap();
    for s in samples {
        w.write_sample(s).unwrap();
    }
    w.finalize().unwrap();
}
