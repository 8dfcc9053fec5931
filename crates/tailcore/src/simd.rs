//! Which SIMD code path the core takes, chosen once per process.
//!
//! Four kernels have a second (or third) build for wider registers, chosen at run time: the
//! Box-Muller block of `rng`, the MLP forward pass of `policy`, the ARIMA lane batch of
//! `arima::lanes` and the value of information's tail moments (`scheduler::voi`). Each build performs the same IEEE operations in the same order (Rust never
//! fuses `a * b + c`), so every path gives the same bits; this module lets a test prove it by
//! forcing each path in turn on one machine.
//!
//! The environment variable `TAILWNCS_SIMD` is read once, on first use:
//! - unset, empty or `auto`: every kernel takes its fastest path on this CPU;
//! - `portable`: every kernel takes its baseline x86-64 (SSE2) or non-x86 build;
//! - `avx2`: the AVX2 builds (the MLP's also uses FMA registers, never fused operations);
//! - `avx512`: the AVX-512 builds of the ARIMA batch, the MLP forward pass and the tail moments,
//!   and the AVX2 build of the Box-Muller block (it has no AVX-512 build).
//!
//! A path the CPU cannot run, or any other value, is an error of `from_env`; the Python bindings
//! raise it when `tailwncs` is imported, so a misspelt value never silently runs another path.

use std::sync::OnceLock;

use crate::error::{Error, Result};

/// The environment variable that forces a path.
pub const ENV_VAR: &str = "TAILWNCS_SIMD";

/// An instruction-set level a kernel can be built for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    Portable,
    Avx2,
    Avx512,
}

impl Level {
    pub fn name(self) -> &'static str {
        match self {
            Level::Portable => "portable",
            Level::Avx2 => "avx2",
            Level::Avx512 => "avx512",
        }
    }

    /// Whether this CPU can run code built for `self`. AVX2 includes FMA here: the MLP's AVX2
    /// build enables both, and every x86-64 CPU with AVX2 has FMA3.
    pub fn available(self) -> bool {
        match self {
            Level::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Level::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            Level::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }
}

/// What the process runs: each kernel's fastest path, or one forced level.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Choice {
    Auto,
    Force(Level),
}

/// Parses a value of `TAILWNCS_SIMD` (None: unset) and checks that this CPU can run it.
pub fn parse(value: Option<&str>) -> Result<Choice> {
    let v = value.map(str::trim).unwrap_or("");
    let level = match v.to_ascii_lowercase().as_str() {
        "" | "auto" => return Ok(Choice::Auto),
        "portable" => Level::Portable,
        "avx2" => Level::Avx2,
        "avx512" => Level::Avx512,
        _ => {
            return Err(Error::invalid(
                ENV_VAR,
                "one of auto, portable, avx2, avx512",
                format!("{v:?}"),
            ))
        }
    };
    if !level.available() {
        return Err(Error::invalid(
            ENV_VAR,
            "a SIMD path this CPU can run",
            format!("{:?} (the CPU lacks {})", v, level.name()),
        ));
    }
    Ok(Choice::Force(level))
}

static CHOICE: OnceLock<Result<Choice>> = OnceLock::new();

/// `TAILWNCS_SIMD`, read and checked once per process.
pub fn from_env() -> Result<Choice> {
    CHOICE
        .get_or_init(|| parse(std::env::var(ENV_VAR).ok().as_deref()))
        .clone()
}

/// The process's choice; an invalid variable (which `from_env` reports) falls back to `Auto`.
pub fn choice() -> Choice {
    from_env().unwrap_or(Choice::Auto)
}

/// The build a kernel whose widest build is `widest` takes: its widest one this CPU has under
/// `auto`, and under a forced level the widest of its builds at or below it.
pub fn level_up_to(widest: Level) -> Level {
    let cap = match choice() {
        Choice::Auto => widest,
        Choice::Force(l) => l.min(widest),
    };
    [Level::Avx512, Level::Avx2]
        .into_iter()
        .find(|&l| l <= cap && l.available())
        .unwrap_or(Level::Portable)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_accepts_the_documented_values_and_names_the_variable_otherwise() {
        assert_eq!(parse(None).unwrap(), Choice::Auto);
        assert_eq!(parse(Some(" Auto ")).unwrap(), Choice::Auto);
        assert_eq!(
            parse(Some("portable")).unwrap(),
            Choice::Force(Level::Portable)
        );
        let err = parse(Some("avx9")).unwrap_err().to_string();
        assert!(err.contains(ENV_VAR) && err.contains("avx9"), "{err}");
        for l in [Level::Avx2, Level::Avx512] {
            assert_eq!(parse(Some(l.name())).is_ok(), l.available());
        }
    }
}
