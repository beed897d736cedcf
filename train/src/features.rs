//! Static features of a window for the baselines: per channel, the mean, the standard deviation
//! and the maximum over time, laid out as `[mean x C, std x C, max x C]` (27 values for the nine
//! channels). The std is the population one (n in the denominator, numpy's default, which the
//! reference baselines used). Not here: the models that read them (`baselines`, `models::mlp`).

/// Number of static features per channel.
pub const PER_CHANNEL: usize = 3;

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
        let values = || {
            window
                .iter()
                .skip(c)
                .step_by(channels)
                .map(|&v| f64::from(v))
        };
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

/// The static features of `n` windows stored back to back (`n * steps * channels` values).
pub fn static_features_all(windows: &[f32], window_len: usize, channels: usize) -> Vec<f32> {
    if window_len == 0 {
        return Vec::new();
    }
    windows
        .chunks_exact(window_len)
        .flat_map(|w| static_features(w, channels))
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
            static_features_all(&w, 2, 1),
            vec![1.0, 0.0, 1.0, 3.0, 0.0, 3.0]
        );
    }
}
