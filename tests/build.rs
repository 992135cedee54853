//! Marks the tests that need a Vulkan driver or the Khronos glTF validator as
//! ignored where there is none.

mod skips;

fn main() {
    println!("cargo::rerun-if-changed=skips.rs");
    skips::probe(&[skips::Need::Vulkan, skips::Need::GltfValidator]);
}
