//! Where the burn models train: burn's pure-Rust `flex` CPU backend by default, or a CUDA GPU
//! when the crate is built with the `cuda` feature (`cargo build --release --features cuda`;
//! CUDA is loaded at run time, so the build needs no toolkit, but cubecl's build script downloads
//! an LLVM bundle, so it needs the internet once). Runs are deterministic for a seed
//! on the CPU only: GPU reductions need not add in the same order twice. The forest always runs
//! on the CPU.

use crate::{Result, TrainError};
use burn::prelude::Device;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// A device as named on the command line and in `run.json`: `cpu`, `cuda` or `cuda:N`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(into = "String", try_from = "String")]
pub enum Compute {
    /// burn's `flex` backend on this machine's cores.
    #[default]
    Cpu,
    /// The CUDA GPU with this index.
    Cuda(usize),
}

impl Compute {
    /// The burn device; a CUDA device in a build without the `cuda` feature is refused.
    pub fn device(self) -> Result<Device> {
        match self {
            Compute::Cpu => Ok(Device::flex()),
            #[cfg(feature = "cuda")]
            Compute::Cuda(index) => Ok(Device::cuda(index)),
            #[cfg(not(feature = "cuda"))]
            Compute::Cuda(_) => Err(TrainError::Config {
                field: "device".into(),
                message: format!(
                    "{self}: this build has no GPU backend; build with \
                     `cargo build --release --features cuda`"
                ),
            }),
        }
    }
}

impl fmt::Display for Compute {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Compute::Cpu => f.write_str("cpu"),
            Compute::Cuda(index) => write!(f, "cuda:{index}"),
        }
    }
}

impl FromStr for Compute {
    type Err = TrainError;

    fn from_str(s: &str) -> Result<Self> {
        let bad = || TrainError::Config {
            field: "device".into(),
            message: format!("`{s}`: expected cpu, cuda or cuda:N"),
        };
        match s.split_once(':') {
            None if s == "cpu" => Ok(Compute::Cpu),
            None if s == "cuda" => Ok(Compute::Cuda(0)),
            Some(("cuda", index)) => index.parse().map(Compute::Cuda).map_err(|_| bad()),
            _ => Err(bad()),
        }
    }
}

impl From<Compute> for String {
    fn from(c: Compute) -> String {
        c.to_string()
    }
}

impl TryFrom<String> for Compute {
    type Error = TrainError;

    fn try_from(s: String) -> Result<Self> {
        s.parse()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_parse_print_and_round_trip_through_json() {
        assert_eq!("cpu".parse::<Compute>().ok(), Some(Compute::Cpu));
        assert_eq!("cuda".parse::<Compute>().ok(), Some(Compute::Cuda(0)));
        assert_eq!("cuda:1".parse::<Compute>().ok(), Some(Compute::Cuda(1)));
        for bad in ["gpu", "cuda:", "cuda:x", "cpu:0", ""] {
            let e = bad.parse::<Compute>().err().map(|e| e.to_string());
            assert_eq!(
                e.as_deref(),
                Some(format!("device: `{bad}`: expected cpu, cuda or cuda:N").as_str())
            );
        }
        assert_eq!(Compute::Cuda(2).to_string(), "cuda:2");
        let json = serde_json::to_string(&Compute::Cuda(1)).ok();
        assert_eq!(json.as_deref(), Some("\"cuda:1\""));
        let back: Option<Compute> = serde_json::from_str("\"cpu\"").ok();
        assert_eq!(back, Some(Compute::Cpu));
        assert!(serde_json::from_str::<Compute>("\"tpu\"").is_err());
    }

    #[cfg(not(feature = "cuda"))]
    #[test]
    fn a_gpu_in_a_cpu_build_is_refused_with_the_feature_to_build() {
        let e = Compute::Cuda(0).device().err().map(|e| e.to_string());
        assert_eq!(
            e.as_deref(),
            Some(
                "device: cuda:0: this build has no GPU backend; build with \
                 `cargo build --release --features cuda`"
            )
        );
        assert!(Compute::Cpu.device().is_ok());
    }
}
