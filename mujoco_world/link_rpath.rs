// The build script of each crate whose binaries link the MuJoCo world (its `mujoco` feature):
// their executables find libmujoco where the build linked it (MUJOCO_DYNAMIC_LINK_DIR, the
// wheel's library that scripts/install_mujoco.sh unpacks) without LD_LIBRARY_PATH. Included
// by their build.rs, whose `main` calls it.
fn link_mujoco_rpath() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    let mujoco = std::env::var_os("CARGO_FEATURE_MUJOCO").is_some();
    if let (true, Ok(dir)) = (mujoco, std::env::var("MUJOCO_DYNAMIC_LINK_DIR")) {
        for kind in ["bins", "examples", "tests", "benches"] {
            println!("cargo::rustc-link-arg-{kind}=-Wl,-rpath,{dir}");
        }
    }
}
