//! Which burn backend trains: flex on the CPU by default; a GPU through the `cuda`
//! or `wgpu` cargo feature, with the same code.

use burn::tensor::Device;

/// The device stage 1 and 2 run on, with autodiff.
pub fn training_device() -> Device {
    base_device().autodiff()
}

/// Name of the backend, for logs.
pub fn backend_name() -> &'static str {
    if cfg!(feature = "cuda") {
        "cuda"
    } else if cfg!(feature = "wgpu") {
        "wgpu"
    } else {
        "flex (CPU)"
    }
}

#[cfg(feature = "cuda")]
fn base_device() -> Device {
    Device::cuda(0)
}

#[cfg(all(feature = "wgpu", not(feature = "cuda")))]
fn base_device() -> Device {
    Device::wgpu(burn::tensor::DeviceKind::default())
}

#[cfg(not(any(feature = "cuda", feature = "wgpu")))]
fn base_device() -> Device {
    Device::flex()
}
