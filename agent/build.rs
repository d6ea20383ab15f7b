//! Gives every binary of this crate (the CLI, the tests) an rpath to the libtorch it was
//! linked against, so that `explorer-agent` runs without LD_LIBRARY_PATH.
//!
//! torch-sys finds libtorch (with LIBTORCH_USE_PYTORCH=1: the active Python's torch package,
//! see scripts/setup-torch.sh) and publishes its lib dir through its `links = "tch"` key, which
//! cargo hands to direct dependents as DEP_TCH_LIBTORCH_LIB.

fn main() {
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    match std::env::var("DEP_TCH_LIBTORCH_LIB") {
        Ok(dir) if !dir.is_empty() => {
            // The libtorch libraries carry their own $ORIGIN-relative rpaths to the CUDA
            // wheels beside them, so this one entry is all the binary needs.
            println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
        }
        _ => println!(
            "cargo:warning=torch-sys did not report its libtorch lib dir; the binary will need LD_LIBRARY_PATH"
        ),
    }
}
