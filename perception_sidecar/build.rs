//! Links the MuJoCo library where the build found it (see mujoco_world/link_rpath.rs). With
//! the `realsense` feature: keeps the symbols of the static libraries linked into our binaries
//! out of their dynamic symbol table. `lz4-sys` (through `rosbag`) exports 45 `LZ4_*`
//! functions that would otherwise take the place of librealsense's own LZ4 in its ROS-bag
//! playback, which then fails (`ROSLZ4_DATA_ERROR: malformed data to decompress`, or
//! "Config cannot be resolved by any active devices / stream combinations").

include!("../mujoco_world/link_rpath.rs");

fn main() {
    println!("cargo::rerun-if-changed=build.rs");
    link_mujoco_rpath();
    if std::env::var_os("CARGO_FEATURE_REALSENSE").is_some() {
        println!("cargo::rustc-link-arg=-Wl,--exclude-libs,ALL");
    }
}
