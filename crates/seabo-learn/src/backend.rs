//! Which implementation computes a learner's gradients, and its burn device (a placeholder in a
//! build without the `burn-reference` feature, which has the fused gradients alone).

use serde::{Deserialize, Serialize};

use crate::error::{LearnError, Result};

/// Which implementation computes the gradients. Both run the same math; their results
/// differ only by float rounding.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GradientBackend {
    /// Hand-written gradients on `gemm`, in parallel over the networks (CPU; the fastest).
    #[default]
    Fused,
    /// burn's autodiff on its `flex` CPU backend (the reference implementation).
    Burn,
    /// burn's autodiff on the default wgpu adapter (Vulkan, Metal, DX12); needs the cargo
    /// feature `wgpu`.
    Wgpu,
    /// burn's autodiff on CUDA device 0; needs the cargo feature `cuda`.
    Cuda,
}

impl GradientBackend {
    /// Every backend's name, as the command line and config files spell it.
    pub const NAMES: [&'static str; 4] = ["fused", "burn", "wgpu", "cuda"];

    /// The burn device this backend computes on, or an error naming the cargo feature a
    /// GPU backend needs when this build lacks it.
    #[cfg(feature = "burn-reference")]
    pub fn device(self) -> Result<Device> {
        match self {
            GradientBackend::Fused | GradientBackend::Burn => Ok(Device::flex()),
            #[cfg(feature = "wgpu")]
            GradientBackend::Wgpu => Ok(burn::tensor::Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
            #[cfg(not(feature = "wgpu"))]
            GradientBackend::Wgpu => missing("wgpu", "wgpu"),
            #[cfg(feature = "cuda")]
            GradientBackend::Cuda => Ok(burn::tensor::Device::cuda(0)),
            #[cfg(not(feature = "cuda"))]
            GradientBackend::Cuda => missing("cuda", "cuda"),
        }
    }

    /// The fused backend's placeholder device, or the error of a backend that needs burn.
    #[cfg(not(feature = "burn-reference"))]
    pub fn device(self) -> Result<Device> {
        match self {
            GradientBackend::Fused => Ok(Device),
            GradientBackend::Burn => missing("burn", "burn-reference"),
            GradientBackend::Wgpu => missing("wgpu", "wgpu"),
            GradientBackend::Cuda => missing("cuda", "cuda"),
        }
    }

    /// The error of a burn backend in a build without burn, where a learner's gradients
    /// reach one (its device was refused when the learner was made, so this is its message).
    #[cfg(not(feature = "burn-reference"))]
    pub(crate) fn unavailable(self) -> LearnError {
        self.device().expect_err("only the fused backend needs no burn")
    }
}

/// The error of a backend whose cargo feature this build lacks (the Python package's command
/// line lacks `burn-reference`; every build lacks the GPU ones unless asked for).
#[allow(dead_code)] // a build with every backend has no use for it
fn missing(backend: &str, feature: &str) -> Result<Device> {
    Err(LearnError::Config(format!(
        "this build has no `{backend}` gradient backend: rebuild with the cargo feature `{feature}` (e.g. \
         `cargo install --path crates/seabo-cli --features {feature}`), or use --gradient-backend fused"
    )))
}

/// The device of burn's gradients.
#[cfg(feature = "burn-reference")]
pub type Device = burn::tensor::Device;

/// No device: this build has the fused gradients alone.
#[cfg(not(feature = "burn-reference"))]
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Device;

impl std::str::FromStr for GradientBackend {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "fused" => Ok(GradientBackend::Fused),
            "burn" => Ok(GradientBackend::Burn),
            "wgpu" => Ok(GradientBackend::Wgpu),
            "cuda" => Ok(GradientBackend::Cuda),
            o => Err(format!("{o:?}: expected one of {}", GradientBackend::NAMES.join(", "))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backends_parse_and_gpu_ones_name_their_feature() {
        for name in GradientBackend::NAMES {
            let b: GradientBackend = name.parse().unwrap();
            assert_eq!(serde_json::to_string(&b).unwrap(), format!("\"{name}\""));
        }
        assert!("gpu".parse::<GradientBackend>().unwrap_err().contains("fused, burn, wgpu, cuda"));
        assert!(GradientBackend::Fused.device().is_ok() && GradientBackend::Burn.device().is_ok());
        #[cfg(not(feature = "cuda"))]
        {
            let e = GradientBackend::Cuda.device().unwrap_err().to_string();
            assert!(e.contains("cargo feature `cuda`") && e.contains("--gradient-backend fused"), "{e}");
        }
    }
}
