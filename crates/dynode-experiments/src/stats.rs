//! The statistics of reports and plots, over seeds: mean and sample standard deviation, and the
//! standard error of the mean (Figure 8's band). [`crate::report`] and [`crate::plot`] both use
//! these; neither computes its own.

/// Mean and sample standard deviation (0 for one value).
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    if xs.len() < 2 {
        return (mean, 0.0);
    }
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

/// The standard error of the mean of `n` values whose sample std is `std` (from [`mean_std`]):
/// `std / sqrt(n)`, the band of the paper's Figure 8.
pub fn standard_error(std: f64, n: usize) -> f64 {
    if n == 0 { 0.0 } else { std / (n as f64).sqrt() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_std_is_sample_std() {
        let (m, s) = mean_std(&[1.0, 2.0, 3.0]);
        assert_eq!(m, 2.0);
        assert!((s - 1.0).abs() < 1e-12);
        assert_eq!(mean_std(&[4.0]), (4.0, 0.0));
    }

    #[test]
    fn standard_error_is_std_over_root_n() {
        let (_, s) = mean_std(&[1.0, 2.0, 3.0, 4.0]);
        assert!((standard_error(s, 4) - s / 2.0).abs() < 1e-15);
        assert_eq!(standard_error(0.0, 1), 0.0);
        assert_eq!(standard_error(1.0, 0), 0.0);
    }
}
