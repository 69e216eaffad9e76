//! The MuJoCo library this process loaded, and MuJoCo Menagerie's Panda on disk.

use std::path::PathBuf;

use crate::error::MujocoError;

/// The MuJoCo release the bindings (`mujoco-rs` 7.0.0) are made for.
pub const MUJOCO_VERSION: &str = "3.17.0";

/// Checks the loaded libmujoco is [`MUJOCO_VERSION`] (the bindings abort on another).
pub fn check_library() -> Result<(), MujocoError> {
    let found = mujoco_rs::mujoco_version();
    if found == MUJOCO_VERSION {
        Ok(())
    } else {
        Err(MujocoError::WrongLibrary {
            found: found.to_string(),
            expected: MUJOCO_VERSION,
        })
    }
}

/// The directory of MuJoCo Menagerie's Panda (`panda.xml`, `assets/`): `OSIL_PANDA_MODEL` if
/// set, else the repository's `models/franka_emika_panda`; checked to hold the model.
pub fn panda_dir() -> Result<PathBuf, MujocoError> {
    let dir = std::env::var_os("OSIL_PANDA_MODEL").map_or_else(
        || PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../models/franka_emika_panda")),
        PathBuf::from,
    );
    let dir = dir.canonicalize().map_err(|e| MujocoError::PandaModel {
        dir: dir.clone(),
        why: e.to_string(),
    })?;
    for file in ["panda.xml", "assets/hand.stl", "assets/finger_0.obj"] {
        if !dir.join(file).is_file() {
            return Err(MujocoError::PandaModel {
                dir,
                why: format!("no {file}"),
            });
        }
    }
    Ok(dir)
}
