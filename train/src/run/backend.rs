//! The backends a run can use, chosen at run time (Burn 0.22 has no backend type parameter).

pub use burn::tensor::Device;

/// The compute backend of a run (`--device`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// Burn's pure-Rust CPU backend (the default).
    Flex,
    /// wgpu: a real GPU, or Mesa's lavapipe on CPU-only machines (cargo feature `wgpu`).
    Wgpu,
    /// NdArray (deprecated in Burn 0.22; cargo feature `ndarray`).
    Ndarray,
}

impl std::str::FromStr for Backend {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "flex" => Ok(Backend::Flex),
            "wgpu" => Ok(Backend::Wgpu),
            "ndarray" => Ok(Backend::Ndarray),
            _ => Err(format!("unknown device '{s}': use flex, wgpu or ndarray")),
        }
    }
}

/// The names `--device` takes (`FromStr`).
pub const NAMES: [&str; 3] = ["flex", "wgpu", "ndarray"];

impl Backend {
    /// The device, or a message saying which cargo feature the binary lacks.
    pub fn device(self) -> Result<Device, String> {
        match self {
            Backend::Flex => Ok(Device::flex()),
            #[cfg(feature = "wgpu")]
            Backend::Wgpu => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
            #[cfg(not(feature = "wgpu"))]
            Backend::Wgpu => Err("this binary was built without wgpu: rebuild with `--features wgpu`".into()),
            #[cfg(feature = "ndarray")]
            #[allow(deprecated)]
            Backend::Ndarray => Ok(Device::ndarray()),
            #[cfg(not(feature = "ndarray"))]
            Backend::Ndarray => Err("this binary was built without ndarray: rebuild with `--features ndarray`".into()),
        }
    }
}
