//! Upper bounds of sizes, checked when configs are validated: a setting whose estimated memory
//! exceeds [`MEMORY_LIMIT`] is an error naming the field and the estimate, instead of
//! "memory allocation failed" or the OOM killer in the middle of a run.
//!
//! The estimates are deliberately simple and generous (they count every buffer that scales with
//! a setting, with fixed per-element sizes that do not depend on the task), so that the same
//! config is valid on every machine: bytes = count x bytes per element x buffers.

/// The cap of every estimate: 8 GiB (fixed, not the machine's memory, so validation is the same
/// everywhere; the shipped configs need well under 1 GiB).
pub const MEMORY_LIMIT: u128 = 8 << 30;

/// Inputs and outputs a network is assumed to have (observation + action of the largest task,
/// walker-walk: 24 + 6, rounded up).
pub const IO_WIDTH: u128 = 64;

/// Bytes per network weight: the f32 value, its gradient and Adam's two moments (16 bytes),
/// and ~24 bytes of checkpoint JSON text.
pub const WEIGHT_BYTES: u128 = 40;

/// Bytes per hidden unit, batch row and network evaluation recorded on the autodiff tape:
/// matmul, bias and activation outputs and their gradients, as f32, rounded up.
pub const ACTIVATION_BYTES: u128 = 32;

/// Bytes per stored transition: 64 numbers (observation, next observation, action, reward,
/// physics state of the largest task, rounded up) x 8 bytes x 8 copies (trajectories, dataset
/// or replay buffer, normalised batches, recordings, checkpoint and JSON text).
pub const TRANSITION_BYTES: u128 = 4096;

/// Bytes per metrics row kept until the run ends (the row, its CSV and checkpoint text and
/// its recording entry).
pub const ROW_BYTES: u128 = 256;

/// `~1.5 GiB`: a byte count for messages.
pub fn human(bytes: u128) -> String {
    const UNITS: [&str; 7] = ["B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"];
    let mut v = bytes as f64;
    let mut unit = 0;
    while v >= 1024.0 && unit + 1 < UNITS.len() {
        v /= 1024.0;
        unit += 1;
    }
    if unit == 0 {
        format!("{bytes} B")
    } else if v < 10.0 {
        format!("~{v:.1} {}", UNITS[unit])
    } else {
        format!("~{v:.0} {}", UNITS[unit])
    }
}

/// `Err` with "{subject} need {estimate} of {object} (limit: 8 GiB ...)" when `bytes`
/// exceeds [`MEMORY_LIMIT`]; the subject is built only then.
pub fn check(bytes: u128, object: &str, subject: impl FnOnce() -> String) -> Result<(), String> {
    if bytes <= MEMORY_LIMIT {
        return Ok(());
    }
    Err(format!(
        "{} need {} of {object} (limit: {} GiB of estimated memory, see \
         docs/reliability.md)",
        subject(),
        human(bytes),
        MEMORY_LIMIT >> 30
    ))
}

/// `a x b x ...`, saturating (the factors come from untrusted configs).
pub fn product(factors: &[u128]) -> u128 {
    factors.iter().fold(1, |acc, &f| acc.saturating_mul(f))
}

/// Weights of an MLP with these hidden widths between [`IO_WIDTH`] inputs and outputs.
pub fn mlp_weights(hidden: &[usize]) -> u128 {
    let mut widths = vec![IO_WIDTH];
    widths.extend(hidden.iter().map(|&h| h as u128));
    widths.push(IO_WIDTH);
    widths.windows(2).fold(0u128, |acc, w| {
        acc.saturating_add(product(&[w[0] + 1, w[1]]))
    })
}

/// Units of one evaluation of an MLP (hidden widths and the output), for activation estimates.
pub fn mlp_units(hidden: &[usize]) -> u128 {
    hidden
        .iter()
        .fold(IO_WIDTH, |acc, &h| acc.saturating_add(h as u128))
}

/// Checks the weights of `copies` MLPs with `hidden` widths; the error's field is
/// `{field}[i]` of the widest layer.
pub fn check_mlp(field: &str, hidden: &[usize], copies: u128) -> Result<(), (String, String)> {
    let bytes = product(&[mlp_weights(hidden), WEIGHT_BYTES, copies]);
    let (i, &w) = match hidden
        .iter()
        .enumerate()
        .max_by_key(|&(i, w)| (*w, usize::MAX - i))
    {
        Some(x) => x,
        None => return Ok(()),
    };
    let nets = if copies > 1 {
        format!(" ({copies} networks)")
    } else {
        String::new()
    };
    check(bytes, "weights", || format!("{w} units{nets}"))
        .map_err(|why| (format!("{field}[{i}]"), why))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn human_sizes() {
        assert_eq!(human(512), "512 B");
        assert_eq!(human(3 << 29), "~1.5 GiB");
        assert_eq!(human(80 << 30), "~80 GiB");
        assert_eq!(human(MEMORY_LIMIT), "~8.0 GiB");
    }

    #[test]
    fn wide_layers_are_rejected_with_the_index_and_estimate() {
        check_mlp("hidden", &[200; 4], 1).unwrap();
        let (field, why) = check_mlp("hidden", &[200, 100_000, 100_000], 1).unwrap_err();
        assert_eq!(field, "hidden[1]");
        assert!(why.starts_with("100000 units need ~"), "{why}");
        assert!(why.contains("GiB of weights (limit: 8 GiB"), "{why}");
        // Saturating: absurd widths do not overflow.
        assert!(check_mlp("h", &[usize::MAX; 3], 5).is_err());
    }
}
