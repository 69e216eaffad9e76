//! What can stop the MuJoCo world, each said with what to do about it.

use std::path::PathBuf;

/// Why the MuJoCo world could not be built, stepped or rendered.
#[derive(Debug, thiserror::Error)]
pub enum MujocoError {
    /// The MuJoCo library loaded is not the one the bindings were made for.
    #[error(
        "libmujoco {found} is loaded, and this build needs {expected}: install it from the PyPI \
         wheel with `bash scripts/install_mujoco.sh` and run through `bash scripts/with_mujoco.sh` \
         (LD_LIBRARY_PATH must not name another MuJoCo)"
    )]
    WrongLibrary {
        /// The version the loaded library reports.
        found: String,
        /// The version the bindings need.
        expected: &'static str,
    },
    /// MuJoCo Menagerie's Panda model is not where it should be.
    #[error(
        "{}: MuJoCo Menagerie's Panda is missing ({why}); it ships in the repository's \
         models/franka_emika_panda (regenerate with `python3 scripts/trim_menagerie_panda.py`), \
         or set OSIL_PANDA_MODEL to a copy",
        dir.display()
    )]
    PandaModel {
        /// Where it was looked for.
        dir: PathBuf,
        /// What is missing.
        why: String,
    },
    /// A scene file MuJoCo refused (its own message names the element at fault).
    #[error("{}: MuJoCo cannot load the scene: {why}", path.display())]
    Scene {
        /// The scene file.
        path: PathBuf,
        /// MuJoCo's message.
        why: String,
    },
    /// The scene loaded but lacks what the world needs (the Panda's joints, a task body).
    #[error("{}: the scene has no {what}", path.display())]
    Missing {
        /// The scene file.
        path: PathBuf,
        /// What is missing.
        what: String,
    },
    /// A world snapshot that does not fit the model (another scene's controller).
    #[error("a world snapshot of {nq} positions and {nv} velocities does not fit this scene's {model_nq} and {model_nv}: the controller runs another scene")]
    Snapshot {
        /// The snapshot's positions.
        nq: usize,
        /// The snapshot's velocities.
        nv: usize,
        /// The model's positions.
        model_nq: usize,
        /// The model's velocities.
        model_nv: usize,
    },
    /// The offscreen renderer could not start or draw.
    #[error(
        "MuJoCo's renderer: {why}; it renders headless through EGL — install Mesa's \
         (`apt-get install libegl-mesa0 libgl1-mesa-dri`) or a GPU driver's"
    )]
    Renderer {
        /// What failed.
        why: String,
    },
    /// The link to the controller (the world's state topic).
    #[error("the world's state topic: {0}")]
    Link(String),
    /// A scene file could not be written.
    #[error(transparent)]
    File(#[from] osil_shared::file_error::FileError),
}
