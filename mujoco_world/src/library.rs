//! The MuJoCo library this process loaded, and MuJoCo Menagerie's Panda on disk.

use std::path::PathBuf;

use crate::error::MujocoError;

/// The MuJoCo release the bindings (`mujoco-rs` 7.0.0) are made for.
pub const MUJOCO_VERSION: &str = "3.17.0";

/// Checks the loaded libmujoco is [`MUJOCO_VERSION`] (the bindings abort on another).
pub fn check_library() -> Result<(), MujocoError> {
    check_version(mujoco_rs::mujoco_version())
}

/// Checks a library that reports `found` is the one the bindings need.
fn check_version(found: &str) -> Result<(), MujocoError> {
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
    panda_dir_at(std::env::var_os("OSIL_PANDA_MODEL").map_or_else(
        || {
            PathBuf::from(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../models/franka_emika_panda"
            ))
        },
        PathBuf::from,
    ))
}

/// `dir`, checked to hold the Panda's model (absolute).
fn panda_dir_at(dir: PathBuf) -> Result<PathBuf, MujocoError> {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn another_mujoco_is_refused_with_what_to_install() {
        assert!(check_version(MUJOCO_VERSION).is_ok());
        let e = check_version("3.3.2").unwrap_err().to_string();
        assert!(e.contains("3.3.2") && e.contains("3.17.0"), "{e}");
        assert!(e.contains("scripts/install_mujoco.sh"), "{e}");
    }

    #[test]
    fn the_shipped_panda_is_found_and_a_missing_one_is_named() {
        let shipped = panda_dir().unwrap();
        assert!(shipped.join("panda.xml").is_file());
        let empty = std::env::temp_dir().join(format!("osil-no-panda-{}", std::process::id()));
        std::fs::create_dir_all(&empty).unwrap();
        let e = panda_dir_at(empty.clone()).unwrap_err().to_string();
        assert!(
            e.contains("no panda.xml") && e.contains("trim_menagerie_panda.py"),
            "{e}"
        );
        let gone = panda_dir_at(empty.join("nowhere")).unwrap_err().to_string();
        assert!(gone.contains("nowhere"), "{gone}");
    }
}
