//! What `say` costs a user: the release binary writing an MP4 of an 85-second text with the
//! default model, measured from outside as a whole process (Festival included; its CPU is
//! in the process's reaped children). For the default face (coarticulation, blinks, head
//! motion) and the still one (`--blinks off --head-motion 0`), run in turns, best of nine
//! (the host's noise only adds time): wall time, CPU time (user + system), the real-time factor per two cores (the speech's
//! seconds over half the CPU seconds), and the MP4's size; then the default face's CPU as
//! a ratio of the still face's. `MIKETALK_SAY_COST_ARGS` adds arguments to both (split on
//! whitespace). Run with `cargo bench --bench say_cost`.

use std::process::Command;
use std::time::Instant;

#[allow(dead_code)]
#[path = "common/release.rs"]
mod release;
#[path = "common/say_text.rs"]
mod say_text;

/// Seventeen seconds more than the shared text's 68: 85 s read aloud.
const MORE: &str = " Now the face says a few more things, so that the text runs a little past \
    a minute and a quarter. Blinks come every few seconds, and the head moves as a person's \
    does when speaking. Nobody should notice that each frame was drawn by a program. \
    And that is the end of this text.";

/// Runs of each face, in turns; the best counts. On this project's virtual machine one run
/// in three or so takes a tenth longer for the host's other work, and at times several in
/// a row do.
const ROUNDS: usize = 9;

/// CPU seconds (user, system) of the reaped children of this process so far.
fn children_cpu() -> (f64, f64) {
    let mut usage = std::mem::MaybeUninit::<libc::rusage>::zeroed();
    // SAFETY: getrusage writes a whole rusage into the pointer it is given, which points at
    // one; RUSAGE_CHILDREN is a valid `who`.
    let usage = unsafe {
        libc::getrusage(libc::RUSAGE_CHILDREN, usage.as_mut_ptr());
        usage.assume_init()
    };
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 / 1e6;
    (secs(usage.ru_utime), secs(usage.ru_stime))
}

#[derive(Clone, Copy)]
struct Run {
    wall: f64,
    cpu: f64,
    seconds: f64,
    bytes: u64,
}

fn say(binary: &std::path::Path, text: &str, out: &std::path::Path, face: &[&str]) -> Run {
    let extra = std::env::var("MIKETALK_SAY_COST_ARGS").unwrap_or_default();
    let (u0, s0) = children_cpu();
    let t0 = Instant::now();
    let output = Command::new(binary)
        .arg("say")
        .arg(text)
        .arg("-o")
        .arg(out)
        .args(face)
        .args(extra.split_whitespace())
        .output()
        .expect("running miketalk say");
    let wall = t0.elapsed().as_secs_f64();
    let (u1, s1) = children_cpu();
    assert!(
        output.status.success(),
        "say failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    // "wrote OUT: 85.32 s, 2133 frames at 25 fps, in 2.10 s"
    let stderr = String::from_utf8_lossy(&output.stderr);
    let seconds = stderr
        .lines()
        .find_map(|l| {
            l.split(": ")
                .nth(1)?
                .split(" s,")
                .next()?
                .parse::<f64>()
                .ok()
        })
        .unwrap_or_else(|| panic!("no length in: {stderr}"));
    Run {
        wall,
        cpu: (u1 - u0) + (s1 - s0),
        seconds,
        bytes: std::fs::metadata(out).map(|m| m.len()).unwrap_or(0),
    }
}

fn main() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let target = release::target_dir();
    let binary = release::release_binary(root, &target);
    let dir = tempfile::tempdir().expect("a temporary folder");
    let text = format!("{}{MORE}", say_text::TEXT);
    let faces: [(&str, &[&str]); 2] = [
        ("default face", &[]),
        (
            "still face (--blinks off --head-motion 0)",
            &["--blinks", "off", "--head-motion", "0"],
        ),
    ];
    let mut best: [Option<Run>; 2] = [None, None];
    let mut cpus: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
    for _ in 0..ROUNDS {
        for (i, (_, args)) in faces.iter().enumerate() {
            let run = say(&binary, &text, &dir.path().join(format!("{i}.mp4")), args);
            cpus[i].push(run.cpu);
            if best[i].is_none_or(|b| run.cpu < b.cpu) {
                best[i] = Some(run);
            }
        }
    }
    for (((name, _), run), cpus) in faces.iter().zip(&best).zip(&mut cpus) {
        let r = run.expect("a run");
        cpus.sort_by(f64::total_cmp);
        println!(
            "say_cost: {name}: {:.1} s of speech; wall {:.2} s ({:.1}× real time); CPU {:.2} s \
             ({:.1}× real time per 2 cores; median of the runs {:.2} s, slowest {:.2} s); MP4 {} \
             KB",
            r.seconds,
            r.wall,
            r.seconds / r.wall,
            r.cpu,
            r.seconds / (r.cpu / 2.0),
            cpus[cpus.len() / 2],
            cpus[cpus.len() - 1],
            r.bytes / 1024
        );
    }
    let (default, still) = (best[0].expect("a run"), best[1].expect("a run"));
    println!(
        "say_cost: the default face costs {:.2}× the still face's CPU; its MP4 is {:.2}× the size",
        default.cpu / still.cpu,
        default.bytes as f64 / still.bytes as f64
    );
}
