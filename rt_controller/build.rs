//! Links the MuJoCo library where the build found it (see mujoco_world/link_rpath.rs).

include!("../mujoco_world/link_rpath.rs");

fn main() {
    link_mujoco_rpath();
}
