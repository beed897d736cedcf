//! Static features of a window for the baselines: per channel, the mean, the standard deviation
//! and the maximum over time, laid out as `[mean x C, std x C, max x C]` (27 values for the nine
//! channels). The std is the population one (n in the denominator, numpy's default, which the
//! reference baselines used). The textured forest reads them and the window's texture beside
//! them ([`textured_features`]). Not here: the models that read them (`baselines`,
//! `models::mlp`).

/// Number of static features per channel.
pub const PER_CHANNEL: usize = 3;

/// Number of texture features per channel ([`textured_features`]).
pub const TEXTURE_PER_CHANNEL: usize = 2;

/// The static features of one time-major window (`steps * channels` values, step by step).
pub fn static_features(window: &[f32], channels: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; PER_CHANNEL * channels];
    if channels == 0 {
        return out;
    }
    let steps = window.len() / channels;
    if steps == 0 {
        return out;
    }
    for c in 0..channels {
        let values = || channel(window, channels, c);
        let mean = values().sum::<f64>() / steps as f64;
        let var = values().map(|v| (v - mean) * (v - mean)).sum::<f64>() / steps as f64;
        let max = values().fold(f64::NEG_INFINITY, f64::max);
        let slot = |k: usize| k * channels + c;
        for (k, v) in [mean, var.sqrt(), max].into_iter().enumerate() {
            if let Some(o) = out.get_mut(slot(k)) {
                *o = v as f32;
            }
        }
    }
    out
}

/// The static features of one window and, after them, its texture: per channel, the spread
/// (population standard deviation) of its first differences and of its second differences,
/// laid out `[mean, std, max, first, second]`, each `x C` (45 values for the nine channels).
/// The twin writes its direction cues into the signal's dynamics more than its level
/// (`sim-physics.md` 2.4: a source behind the board arrives through a wake filter with half the
/// fluctuation; 2.5: the fluctuation falls with the distance to the source), which means,
/// deviations and maxima do not see; `scensory sim calibrate` found it first. Both spreads
/// scale with a channel's scale, so a forest splits scaled and raw windows alike.
pub fn textured_features(window: &[f32], channels: usize) -> Vec<f32> {
    let mut out = static_features(window, channels);
    out.extend(texture(window, channels));
    out
}

/// [`textured_features`]' texture part, `[first x C, second x C]`.
fn texture(window: &[f32], channels: usize) -> Vec<f32> {
    let spreads = difference_spreads(window, channels);
    (0..TEXTURE_PER_CHANNEL)
        .flat_map(|k| spreads.iter().map(move |s| s[k] as f32))
        .collect()
}

/// Per channel of a time-major window, the spread (population standard deviation) of its
/// first differences over time and of its second differences, `[first, second]` (0 where a
/// window is too short to difference).
pub fn difference_spreads(window: &[f32], channels: usize) -> Vec<[f64; 2]> {
    if channels == 0 {
        return Vec::new();
    }
    (0..channels)
        .map(|c| {
            let values: Vec<f64> = channel(window, channels, c).collect();
            let first: Vec<f64> = values.windows(2).map(|d| d[1] - d[0]).collect();
            let second: Vec<f64> = first.windows(2).map(|d| d[1] - d[0]).collect();
            [spread(&first), spread(&second)]
        })
        .collect()
}

/// Channel `c` of a time-major window of `channels` channels (at least one), step by step.
fn channel(window: &[f32], channels: usize, c: usize) -> impl Iterator<Item = f64> + '_ {
    window
        .iter()
        .skip(c)
        .step_by(channels)
        .map(|&v| f64::from(v))
}

/// The population standard deviation of `values` (0 for none).
fn spread(values: &[f64]) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    (values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n).sqrt()
}

/// The features `of` `n` windows stored back to back (`n * steps * channels` values), window by
/// window.
pub fn each_window(
    windows: &[f32],
    window_len: usize,
    channels: usize,
    of: fn(&[f32], usize) -> Vec<f32>,
) -> Vec<f32> {
    if window_len == 0 {
        return Vec::new();
    }
    windows
        .chunks_exact(window_len)
        .flat_map(|w| of(w, channels))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_std_max_per_channel_by_hand() {
        // Two channels, four steps (time-major): channel 0 = 1, 2, 3, 6; channel 1 = -1, -1, -1, -1.
        let w = [1.0, -1.0, 2.0, -1.0, 3.0, -1.0, 6.0, -1.0];
        let f = static_features(&w, 2);
        // Channel 0: mean 12/4 = 3; deviations -2, -1, 0, 3 -> squares 4 + 1 + 0 + 9 = 14,
        // variance 14/4 = 3.5, std sqrt(3.5); max 6. Channel 1: mean -1, std 0, max -1.
        assert_eq!(f.len(), 6);
        assert_eq!(f[0], 3.0);
        assert_eq!(f[1], -1.0);
        assert!((f[2] - 3.5f32.sqrt()).abs() < 1e-6);
        assert_eq!(f[3], 0.0);
        assert_eq!(f[4], 6.0);
        assert_eq!(f[5], -1.0);
    }

    #[test]
    fn many_windows_are_featured_one_by_one() {
        let w = [1.0, 1.0, 3.0, 3.0];
        // Two windows of two steps of one channel: (1, 1) and (3, 3).
        assert_eq!(
            each_window(&w, 2, 1, static_features),
            vec![1.0, 0.0, 1.0, 3.0, 0.0, 3.0]
        );
    }

    #[test]
    fn texture_is_the_spread_of_the_first_and_second_differences_by_hand() {
        // Two channels, four steps: channel 0 = 1, 2, 3, 6; channel 1 = 0, 2, 0, 2.
        let w = [1.0, 0.0, 2.0, 2.0, 3.0, 0.0, 6.0, 2.0];
        let f = textured_features(&w, 2);
        assert_eq!(f.len(), 10);
        assert_eq!(f[..6], static_features(&w, 2)[..]);
        // Channel 0: first differences 1, 1, 3 (mean 5/3; deviations -2/3, -2/3, 4/3 ->
        // squares 4/9 + 4/9 + 16/9 = 24/9, over 3: 8/9), second 0, 2 (mean 1, std 1).
        // Channel 1: first 2, -2, 2 (mean 2/3; deviations 4/3, -8/3, 4/3 -> 16/9 + 64/9 + 16/9
        // = 96/9, over 3: 32/9), second -4, 4 (std 4).
        assert!((f[6] - (8.0f32 / 9.0).sqrt()).abs() < 1e-6, "{f:?}");
        assert!((f[7] - (32.0f32 / 9.0).sqrt()).abs() < 1e-6, "{f:?}");
        assert!((f[8] - 1.0).abs() < 1e-6, "{f:?}");
        assert!((f[9] - 4.0).abs() < 1e-6, "{f:?}");
    }

    #[test]
    fn texture_scales_with_the_channel_and_ignores_its_offset() {
        let w = [1.0f32, 0.0, 2.0, 2.0, 3.0, 0.0, 6.0, 2.0];
        let moved: Vec<f32> = w.iter().map(|v| 3.0 * v + 5.0).collect();
        let (a, b) = (texture(&w, 2), texture(&moved, 2));
        for (x, y) in a.iter().zip(&b) {
            assert!((3.0 * x - y).abs() < 1e-5, "{a:?} {b:?}");
        }
    }

    #[test]
    fn a_window_too_short_to_difference_has_no_texture() {
        assert_eq!(textured_features(&[4.0], 1), vec![4.0, 0.0, 4.0, 0.0, 0.0]);
        assert_eq!(textured_features(&[], 3).len(), 15);
    }
}
