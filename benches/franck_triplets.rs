//! The morph against the whole FG-NET clip (issue 6): for every triplet (t, t+g/2, t+g) with
//! t a multiple of g, g = 8 and 12, the morph of frames t and t+g at α = 0.5 is compared with
//! frame t+g/2, beside a cross-dissolve, by PSNR and SSIM over the pixels that move.
//! Triplets touching a frame the default model's visemes were taken from are held out.
//! Beside them, the anchor: the same morph driven by OpenCV's DIS flow (preset medium,
//! through scripts/dis_flow.py in a Python with opencv-python-headless: `DIS_PYTHON`, or
//! ~/.cache/miketalk/venv-dis/bin/python; without one the anchor is left out, said so).
//! `MORPH_TRY=consistency=0.5,…` tries other morph settings (see `morph::Settings::with`).
//! Run with `cargo bench --bench franck_triplets`; it prints one line per gap and a summary
//! line per gap in the README's form.

#[path = "../tests/common/mod.rs"]
mod common;

use std::time::Instant;

use common::{franck_clip, moving_mask, psnr_masked, ssim_masked};
use image::RgbImage;
use miketalk_core::flow::{self, Flow, Plane, SparseFlow};
use miketalk_core::model::extract::FrameList;
use miketalk_core::morph::{self, Morpher};
use rayon::prelude::*;

fn dissolve(a: &RgbImage, b: &RgbImage) -> RgbImage {
    let mut out = a.clone();
    for (o, q) in out.iter_mut().zip(b.iter()) {
        *o = (u16::from(*o) + u16::from(*q)).div_ceil(2) as u8;
    }
    out
}

/// (morph PSNR, morph SSIM, dissolve PSNR, dissolve SSIM, median motion in px over the
/// moving pixels, DIS-driven morph PSNR and SSIM, NaN without DIS flows) for one triplet.
fn score(
    a: &RgbImage,
    truth: &RgbImage,
    b: &RgbImage,
    dis: Option<(Flow, Flow)>,
    key: (usize, usize),
) -> Option<[f64; 7]> {
    let mask = moving_mask(a, b);
    if mask.iter().filter(|&&m| m).count() < 200 {
        return None; // nothing moves: both predict the frame perfectly
    }
    let settings = flow::Settings::visemes();
    let (la, lb) = (Plane::luma(a), Plane::luma(b));
    let (dense, back) = ours(&la, &lb, &settings, key);
    let mut motion: Vec<f32> = (0..mask.len())
        .filter(|&i| mask[i])
        .map(|i| dense.u[i].hypot(dense.v[i]))
        .collect();
    motion.sort_by(f32::total_cmp);
    let c0 = SparseFlow::from_dense(&dense, 0.05);
    let c1 = SparseFlow::from_dense(&back, 0.05);
    let (w, h) = a.dimensions();
    let mut out = RgbImage::new(w, h);
    Morpher::with_settings(w as usize, h as usize, settings_tried()).morph(
        a.as_raw(),
        b.as_raw(),
        &c0,
        &c1,
        0.5,
        &mut out,
    );
    let plain = dissolve(a, b);
    let (mut dis_psnr, mut dis_ssim) = (f64::NAN, f64::NAN);
    if let Some((forward, backward)) = dis {
        // Kept as the model keeps its own: motion under the same threshold is still.
        let (d0, d1) = (
            SparseFlow::from_dense(&forward, 0.05),
            SparseFlow::from_dense(&backward, 0.05),
        );
        let mut anchor = RgbImage::new(w, h);
        Morpher::with_settings(w as usize, h as usize, settings_tried()).morph(
            a.as_raw(),
            b.as_raw(),
            &d0,
            &d1,
            0.5,
            &mut anchor,
        );
        (dis_psnr, dis_ssim) = (
            psnr_masked(&anchor, truth, &mask),
            ssim_masked(&anchor, truth, &mask),
        );
    }
    Some([
        psnr_masked(&out, truth, &mask),
        ssim_masked(&out, truth, &mask),
        psnr_masked(&plain, truth, &mask),
        ssim_masked(&plain, truth, &mask),
        f64::from(motion[motion.len() / 2]),
        dis_psnr,
        dis_ssim,
    ])
}

/// The morph's settings, with what `MORPH_TRY` changes (see `morph::Settings::with`).
fn settings_tried() -> morph::Settings {
    let settings = morph::Settings::default();
    match std::env::var("MORPH_TRY") {
        Ok(spec) => settings
            .with(&spec)
            .unwrap_or_else(|e| panic!("MORPH_TRY: {e}")),
        Err(_) => settings,
    }
}

/// Our flows between `a` and `b` both ways; with `TRIPLETS_FLOW_CACHE=folder` kept there
/// by `key` (gap, start) and read back on later runs, so that a change to the morph alone
/// is measured in a minute (clear the folder when the flow changes).
fn ours(a: &Plane, b: &Plane, settings: &flow::Settings, key: (usize, usize)) -> (Flow, Flow) {
    let compute = || (flow::compute(a, b, settings), flow::compute(b, a, settings));
    let Some(dir) = std::env::var_os("TRIPLETS_FLOW_CACHE") else {
        return compute();
    };
    let dir = std::path::Path::new(&dir);
    let path = |way: &str| dir.join(format!("{way}_{}_{}.flo", key.0, key.1));
    let read = |way: &str| {
        let mut file = std::fs::File::open(path(way)).ok()?;
        flow::flo::read(&mut file).ok()
    };
    if let (Some(f), Some(g)) = (read("fwd"), read("bwd")) {
        return (f, g);
    }
    let (f, g) = compute();
    std::fs::create_dir_all(dir).expect("the flow cache folder");
    for (way, flow) in [("fwd", &f), ("bwd", &g)] {
        let mut file = std::fs::File::create(path(way)).expect("a cached flow file");
        flow::flo::write(flow, &mut file).expect("writing a cached flow");
    }
    (f, g)
}

/// The Python that runs scripts/dis_flow.py, if there is one with OpenCV.
fn dis_python() -> Option<std::path::PathBuf> {
    let path = std::env::var_os("DIS_PYTHON").map(Into::into).or_else(|| {
        std::env::var_os("HOME")
            .map(|h| std::path::Path::new(&h).join(".cache/miketalk/venv-dis/bin/python"))
    })?;
    path.exists().then_some(path)
}

/// DIS's flows (there and back) by (gap, start).
type DisFlows = std::collections::HashMap<(usize, usize), (Flow, Flow)>;

/// DIS's flows for each pair (frames t and t + g, keyed `g_t`): written as PNGs into a
/// folder under target/, flowed by scripts/dis_flow.py (unless an earlier run left them
/// all), read back.
fn dis_flows(frames: &[RgbImage], pairs: &[(usize, usize)]) -> Result<DisFlows, String> {
    let python = dis_python().ok_or(
        "no Python with OpenCV (set DIS_PYTHON, or: python3 -m venv ~/.cache/miketalk/venv-dis \
         && ~/.cache/miketalk/venv-dis/bin/pip install opencv-python-headless numpy)",
    )?;
    let dir = std::path::Path::new("target/franck-triplets-dis");
    let have = |g: usize, t: usize| {
        ["fwd", "bwd"]
            .iter()
            .all(|way| dir.join(format!("{way}_{g}_{t}.flo")).exists())
    };
    // The clip does not change: flows from an earlier run are DIS's still.
    if !pairs.iter().all(|&(g, t)| have(g, t)) {
        write_dis(frames, pairs, dir, &python)?;
    }
    let read = |name: String| -> Result<Flow, String> {
        let path = dir.join(&name);
        let mut file = std::fs::File::open(&path).map_err(|e| format!("{name}: {e}"))?;
        flow::flo::read(&mut file).map_err(|e| format!("{name}: {e}"))
    };
    pairs
        .iter()
        .map(|&(g, t)| {
            Ok((
                (g, t),
                (
                    read(format!("fwd_{g}_{t}.flo"))?,
                    read(format!("bwd_{g}_{t}.flo"))?,
                ),
            ))
        })
        .collect()
}

/// The pairs as PNGs into `dir`, and DIS's flows of them beside.
fn write_dis(
    frames: &[RgbImage],
    pairs: &[(usize, usize)],
    dir: &std::path::Path,
    python: &std::path::Path,
) -> Result<(), String> {
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    for &(g, t) in pairs {
        for (name, frame) in [("a", &frames[t]), ("b", &frames[t + g])] {
            let path = dir.join(format!("{name}_{g}_{t}.png"));
            frame
                .save(&path)
                .map_err(|e| format!("{}: {e}", path.display()))?;
        }
    }
    let status = std::process::Command::new(python)
        .arg("scripts/dis_flow.py")
        .arg(dir)
        .status()
        .map_err(|e| format!("{}: {e}", python.display()))?;
    if !status.success() {
        return Err(format!("scripts/dis_flow.py failed ({status})"));
    }
    Ok(())
}

fn main() {
    let started = Instant::now();
    let list = FrameList::load(std::path::Path::new("models/franck/frames.toml"))
        .expect("models/franck/frames.toml loads");
    let mut used: Vec<usize> = list.visemes.iter().map(|v| v.frame).collect();
    used.push(list.reference);
    let frames: Vec<RgbImage> = miketalk_core::video::Frames::open(&franck_clip())
        .expect("the clip opens")
        .map(|f| f.expect("the clip decodes").1)
        .collect();
    println!(
        "{} frames decoded in {:.1} s",
        frames.len(),
        started.elapsed().as_secs_f64()
    );
    let held = |g: usize| -> (Vec<usize>, Vec<usize>) {
        let all: Vec<usize> = (0..frames.len().saturating_sub(g)).step_by(g).collect();
        let starts = all
            .iter()
            .copied()
            .filter(|&t| !used.iter().any(|&u| u >= t && u <= t + g))
            .collect();
        (all, starts)
    };
    let pairs: Vec<(usize, usize)> = [8usize, 12]
        .into_iter()
        .flat_map(|g| held(g).1.into_iter().map(move |t| (g, t)))
        .collect();
    let t0 = Instant::now();
    let mut dis = match dis_flows(&frames, &pairs) {
        Ok(d) => {
            println!(
                "DIS flows of {} pairs in {:.0} s",
                d.len(),
                t0.elapsed().as_secs_f64()
            );
            d
        }
        Err(e) => {
            println!("the DIS anchor is left out: {e}");
            Default::default()
        }
    };
    for g in [8usize, 12] {
        let (all, starts) = held(g);
        let t0 = Instant::now();
        let jobs: Vec<(usize, Option<(Flow, Flow)>)> =
            starts.iter().map(|&t| (t, dis.remove(&(g, t)))).collect();
        let scores: Vec<[f64; 7]> = jobs
            .into_par_iter()
            .filter_map(|(t, d)| score(&frames[t], &frames[t + g / 2], &frames[t + g], d, (g, t)))
            .collect();
        let n = scores.len() as f64;
        let mean = |k: usize| scores.iter().map(|s| s[k]).sum::<f64>() / n;
        let wins = scores.iter().filter(|s| s[0] > s[2] && s[1] > s[3]).count();
        println!(
            "g = {g:2}: {} triplets ({} held out, {} without motion): morph {:.2} dB / SSIM {:.4}, dissolve {:.2} dB / SSIM {:.4}; morph better in both on {wins} ({:.0} %), {:.0} s",
            scores.len(),
            all.len() - starts.len(),
            starts.len() - scores.len(),
            mean(0),
            mean(1),
            mean(2),
            mean(3),
            100.0 * wins as f64 / n,
            t0.elapsed().as_secs_f64()
        );
        if scores.iter().all(|s| !s[5].is_nan()) {
            let wins = scores.iter().filter(|s| s[0] > s[5] && s[1] > s[6]).count();
            println!(
                "        anchor, the morph driven by DIS medium: {:.2} dB / SSIM {:.4} (ours {:+.2} dB / {:+.4}); ours better in both on {wins} ({:.0} %)",
                mean(5),
                mean(6),
                mean(0) - mean(5),
                mean(1) - mean(6),
                100.0 * wins as f64 / n
            );
        }
        // Where it wins and loses: by how far the moving pixels move.
        for (lo, hi) in [(0.0, 1.0), (1.0, 3.0), (3.0, f64::INFINITY)] {
            let bucket: Vec<&[f64; 7]> =
                scores.iter().filter(|s| s[4] >= lo && s[4] < hi).collect();
            if bucket.is_empty() {
                continue;
            }
            let k = bucket.len() as f64;
            let wins = bucket.iter().filter(|s| s[0] > s[2] && s[1] > s[3]).count();
            println!(
                "        median motion {lo}–{hi} px: {} triplets, morph − dissolve {:+.2} dB / {:+.4} SSIM, better in both on {:.0} %",
                bucket.len(),
                bucket.iter().map(|s| s[0] - s[2]).sum::<f64>() / k,
                bucket.iter().map(|s| s[1] - s[3]).sum::<f64>() / k,
                100.0 * wins as f64 / k
            );
            if bucket.iter().all(|s| !s[5].is_nan()) {
                println!(
                    "          ours − DIS-driven {:+.3} dB / {:+.4} SSIM",
                    bucket.iter().map(|s| s[0] - s[5]).sum::<f64>() / k,
                    bucket.iter().map(|s| s[1] - s[6]).sum::<f64>() / k,
                );
            }
        }
    }
}
