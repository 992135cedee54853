//! Builds the Embree benchmark shim, only with the optional `embree` feature (which
//! needs Debian's libembree-dev); the default build needs no C library. Marks the
//! tests that need the shared assets or Slurm as ignored where they are absent.

#[path = "../tests/skips.rs"]
mod skips;

fn main() {
    println!("cargo:rerun-if-changed=embree/shim.c");
    println!("cargo:rerun-if-changed=../tests/skips.rs");
    skips::probe(&[skips::Need::Assets, skips::Need::Slurm]);
    #[cfg(feature = "embree")]
    {
        cc::Build::new().file("embree/shim.c").opt_level(3).compile("nbf_embree_shim");
        println!("cargo:rustc-link-lib=embree3");
    }
}
