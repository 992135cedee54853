//! Marks the tests that need a Vulkan driver as ignored where there is none.

#[path = "../../tests/skips.rs"]
mod skips;

fn main() {
    println!("cargo:rerun-if-changed=../../tests/skips.rs");
    skips::probe(&[skips::Need::Vulkan]);
}
