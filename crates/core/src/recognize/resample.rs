//! A streaming resampler to the recognizer's rate: band-limited interpolation with a
//! Kaiser-windowed sinc, the same output whatever the chunks the input comes in.

/// Zero crossings of the sinc on each side of a point.
const HALF_TAPS: usize = 16;
/// The Kaiser window's β: about 80 dB of stop-band.
const BETA: f64 = 8.0;
/// The pass band, as a share of the lower rate's Nyquist frequency.
const PASS: f64 = 0.9;

/// Resamples a stream of mono samples from one rate to another.
#[derive(Debug, Clone)]
pub struct Resampler {
    from: u32,
    to: u32,
    /// Input samples kept: those the next outputs still reach back to.
    history: Vec<f64>,
    /// The index in the whole input stream of `history[0]`.
    first: u64,
    /// Output samples made so far.
    made: u64,
    /// The sinc's scale: the cut-off as a share of the input's sampling frequency.
    cutoff: f64,
}

impl Resampler {
    pub fn new(from: u32, to: u32) -> Resampler {
        assert!(from > 0 && to > 0, "a rate of zero");
        Resampler {
            from,
            to,
            history: Vec::new(),
            first: 0,
            made: 0,
            cutoff: PASS * f64::from(from.min(to)) / f64::from(from) / 2.0,
        }
    }

    /// The samples at the output rate that `input` completes (the last few wait for the
    /// input after them, or [`Resampler::finish`]).
    pub fn push(&mut self, input: &[i16]) -> Vec<i16> {
        if self.from == self.to {
            return input.to_vec();
        }
        self.history.extend(input.iter().map(|&s| f64::from(s)));
        self.drain()
    }

    /// The rest: the input's end as if silence followed.
    pub fn finish(&mut self) -> Vec<i16> {
        if self.from == self.to {
            return Vec::new();
        }
        let total = self.first + self.history.len() as u64;
        // Every output whose time is before the input's end.
        let wanted = (total * u64::from(self.to)).div_ceil(u64::from(self.from));
        self.history
            .extend(std::iter::repeat_n(0.0, self.reach() + 1));
        let mut out = self.drain();
        out.truncate(
            out.len()
                .min((wanted - (self.made - out.len() as u64)) as usize),
        );
        *self = Resampler::new(self.from, self.to);
        out
    }

    /// Input samples each side of a point that its output depends on.
    fn reach(&self) -> usize {
        (HALF_TAPS as f64 / (2.0 * self.cutoff)).ceil() as usize
    }

    /// Every output whose input is all there.
    fn drain(&mut self) -> Vec<i16> {
        let reach = self.reach() as i64;
        let end = self.first + self.history.len() as u64;
        let step = f64::from(self.from) / f64::from(self.to);
        let mut out = Vec::new();
        loop {
            let t = self.made as f64 * step;
            let centre = t.floor() as i64;
            if (centre + reach) as u64 >= end {
                break;
            }
            let mut sum = 0.0;
            for k in centre - reach + 1..=centre + reach {
                if k < 0 {
                    continue;
                }
                let Some(&x) = self.history.get((k as u64 - self.first) as usize) else {
                    continue;
                };
                sum += x * self.kernel(t - k as f64);
            }
            out.push(sum.round().clamp(-32768.0, 32767.0) as i16);
            self.made += 1;
        }
        // Keep what the next output reaches back to.
        let next = (self.made as f64 * step).floor() as i64 - reach + 1;
        let keep_from = (next.max(0) as u64).max(self.first);
        let drop = ((keep_from - self.first) as usize).min(self.history.len());
        self.history.drain(..drop);
        self.first += drop as u64;
        out
    }

    /// The low-pass kernel at `x` input samples from a point.
    fn kernel(&self, x: f64) -> f64 {
        let fc = self.cutoff;
        let half = HALF_TAPS as f64 / (2.0 * fc);
        if x.abs() >= half {
            return 0.0;
        }
        let arg = 2.0 * fc * x;
        let sinc = if arg == 0.0 {
            1.0
        } else {
            (std::f64::consts::PI * arg).sin() / (std::f64::consts::PI * arg)
        };
        let r = x / half;
        2.0 * fc * sinc * bessel_i0(BETA * (1.0 - r * r).sqrt()) / bessel_i0(BETA)
    }
}

/// The modified Bessel function of the first kind, order 0, by its series.
fn bessel_i0(x: f64) -> f64 {
    let (mut sum, mut term, q) = (1.0, 1.0, x * x / 4.0);
    for k in 1..50 {
        term *= q / (k * k) as f64;
        sum += term;
        if term < sum * 1e-12 {
            break;
        }
    }
    sum
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tone(rate: u32, hz: f64, seconds: f64, amplitude: f64) -> Vec<i16> {
        (0..(f64::from(rate) * seconds) as usize)
            .map(|i| {
                (amplitude * (2.0 * std::f64::consts::PI * hz * i as f64 / f64::from(rate)).sin())
                    as i16
            })
            .collect()
    }

    fn whole(from: u32, input: &[i16], chunk: usize) -> Vec<i16> {
        let mut r = Resampler::new(from, 16000);
        let mut out: Vec<i16> = input.chunks(chunk).flat_map(|c| r.push(c)).collect();
        out.extend(r.finish());
        out
    }

    /// RMS over the middle, away from the ends.
    fn rms(x: &[i16]) -> f64 {
        let mid = &x[x.len() / 4..x.len() * 3 / 4];
        (mid.iter().map(|&s| f64::from(s).powi(2)).sum::<f64>() / mid.len() as f64).sqrt()
    }

    #[test]
    fn a_tone_in_the_pass_band_keeps_its_pitch_and_level_and_the_length_is_kept() {
        for from in [22050, 44100, 48000, 8000] {
            let input = tone(from, 1000.0, 1.0, 10000.0);
            let out = whole(from, &input, 441);
            let expected = (input.len() as u64 * 16000).div_ceil(u64::from(from)) as usize;
            assert_eq!(out.len(), expected, "{from} Hz");
            let level = rms(&out) / rms(&input);
            assert!((level - 1.0).abs() < 0.02, "{from} Hz: level {level:.3}");
            let crossings = out.windows(2).filter(|w| (w[0] < 0) != (w[1] < 0)).count();
            // 1000 Hz: 2000 crossings a second.
            assert!((1990..=2010).contains(&crossings), "{from} Hz: {crossings}");
        }
    }

    #[test]
    fn a_tone_above_the_output_nyquist_is_not_folded_into_the_band() {
        // 11 kHz at 48 kHz would alias to 5 kHz at 16 kHz.
        let input = tone(48000, 11000.0, 1.0, 10000.0);
        let out = whole(48000, &input, 960);
        let db = 20.0 * (rms(&out) / rms(&input)).max(1e-9).log10();
        assert!(db < -60.0, "{db:.1} dB");
    }

    #[test]
    fn any_chunking_gives_the_same_samples() {
        let input: Vec<i16> = tone(44100, 440.0, 0.5, 8000.0)
            .iter()
            .zip(tone(44100, 3100.0, 0.5, 4000.0))
            .map(|(a, b)| a + b)
            .collect();
        let one = whole(44100, &input, input.len());
        for chunk in [1, 7, 160, 441, 1000] {
            assert_eq!(whole(44100, &input, chunk), one, "chunks of {chunk}");
        }
        assert_eq!(whole(16000, &input, 7), input, "16 kHz is passed as it is");
    }
}
