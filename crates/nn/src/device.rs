//! Device selection.

use candle_core::Device;

use crate::error::{Error, Result};

/// `"cpu"`, or `"cuda"` / `"cuda:N"` when built with the `cuda` feature.
pub fn parse_device(name: &str) -> Result<Device> {
    match name {
        "cpu" => Ok(Device::Cpu),
        n if n == "cuda" || n.starts_with("cuda:") => cuda(n),
        other => Err(Error::Config(format!(
            "unknown device '{other}' (use cpu or cuda[:N])"
        ))),
    }
}

#[cfg(feature = "cuda")]
fn cuda(name: &str) -> Result<Device> {
    let ordinal = match name.strip_prefix("cuda:") {
        Some(n) => n
            .parse()
            .map_err(|_| Error::Config(format!("bad CUDA device '{name}'")))?,
        None => 0,
    };
    Ok(Device::new_cuda(ordinal)?)
}

#[cfg(not(feature = "cuda"))]
fn cuda(name: &str) -> Result<Device> {
    Err(Error::Config(format!(
        "device '{name}' needs the `cuda` cargo feature (build with --features cuda)"
    )))
}

/// Runs `f` with candle's CPU kernels on a pool of `threads` threads (0: rayon's global pool,
/// one thread per core). At the tiny presets' sizes one thread trains faster than two on a
/// 2-core machine (the split and the synchronisation cost more than the second core gives);
/// `docs/benchmarks.md` has the measurements.
pub fn with_threads<T>(threads: usize, f: impl FnOnce() -> T + Send) -> Result<T>
where
    T: Send,
{
    if threads == 0 {
        return Ok(f());
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| Error::Config(format!("a pool of {threads} threads: {e}")))?;
    Ok(pool.install(f))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_devices() {
        assert!(parse_device("cpu").unwrap().is_cpu());
        assert!(
            parse_device("tpu")
                .unwrap_err()
                .to_string()
                .contains("unknown device 'tpu'")
        );
        #[cfg(not(feature = "cuda"))]
        assert!(
            parse_device("cuda")
                .unwrap_err()
                .to_string()
                .contains("cuda")
        );
    }
}
