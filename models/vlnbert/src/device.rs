//! [`DeviceSpec`]: the one spelling of a burn device across the tools and configs.

use std::fmt;
use std::str::FromStr;

use crate::VlnBertError;

/// A burn device by name: `cpu`/`flex` (pure-Rust flex backend), `tch-cpu`, `tch-cuda[:N]`
/// (libtorch, feature `tch`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum DeviceSpec {
    /// burn flex (pure-Rust CPU); spelled `cpu` (or `flex`).
    #[default]
    Flex,
    /// libtorch on the CPU.
    TchCpu,
    /// libtorch on CUDA device N (`tch-cuda` = `tch-cuda:0`).
    TchCuda(usize),
}

/// Error of [`DeviceSpec::from_str`] and [`DeviceSpec::device`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DeviceError {
    #[error("unknown device {spec:?}; expected cpu, flex, tch-cpu, tch-cuda or tch-cuda:N")]
    Unknown { spec: String },
    #[error("device {spec}: libtorch devices need the `tch` feature (cargo … --features tch)")]
    NeedsTch { spec: DeviceSpec },
}

impl FromStr for DeviceSpec {
    type Err = DeviceError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "cpu" | "flex" => Ok(Self::Flex),
            "tch-cpu" => Ok(Self::TchCpu),
            "tch-cuda" => Ok(Self::TchCuda(0)),
            _ => match s.strip_prefix("tch-cuda:").map(str::parse::<usize>) {
                Some(Ok(n)) => Ok(Self::TchCuda(n)),
                _ => Err(DeviceError::Unknown { spec: s.into() }),
            },
        }
    }
}

impl fmt::Display for DeviceSpec {
    /// Canonical spelling: `cpu`, `tch-cpu`, `tch-cuda:N`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Flex => f.write_str("cpu"),
            Self::TchCpu => f.write_str("tch-cpu"),
            Self::TchCuda(n) => write!(f, "tch-cuda:{n}"),
        }
    }
}

impl serde::Serialize for DeviceSpec {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for DeviceSpec {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = <std::borrow::Cow<'de, str>>::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

impl DeviceSpec {
    /// True for the libtorch devices.
    pub fn is_tch(self) -> bool {
        !matches!(self, Self::Flex)
    }

    /// The burn device (without autodiff); libtorch devices need feature `tch`.
    #[allow(deprecated)] // burn-tch is marked deprecated upstream but works in 0.22.1
    pub fn device(self) -> Result<burn::tensor::Device, VlnBertError> {
        match self {
            Self::Flex => Ok(burn::tensor::Device::flex()),
            #[cfg(feature = "tch")]
            Self::TchCpu => Ok(burn::tensor::Device::libtorch()),
            #[cfg(feature = "tch")]
            Self::TchCuda(n) => Ok(burn::tensor::Device::libtorch_cuda(n)),
            #[cfg(not(feature = "tch"))]
            spec => Err(DeviceError::NeedsTch { spec }.into()),
        }
    }
}

/// Devices the tests and tools run on: flex, plus libtorch CPU with feature `tch`.
#[allow(deprecated)]
pub fn test_devices() -> Vec<(DeviceSpec, burn::tensor::Device)> {
    #[allow(unused_mut)]
    let mut v = vec![(DeviceSpec::Flex, burn::tensor::Device::flex())];
    #[cfg(feature = "tch")]
    v.push((DeviceSpec::TchCpu, burn::tensor::Device::libtorch()));
    v
}
