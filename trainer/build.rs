//! Builds the Embree benchmark shim, only with the optional `embree` feature (which
//! needs Debian's libembree-dev); the default build needs no C library.

fn main() {
    println!("cargo:rerun-if-changed=embree/shim.c");
    #[cfg(feature = "embree")]
    {
        cc::Build::new().file("embree/shim.c").opt_level(3).compile("nbf_embree_shim");
        println!("cargo:rustc-link-lib=embree3");
    }
}
