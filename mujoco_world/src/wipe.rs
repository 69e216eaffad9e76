//! The smudge and what wipes it: a cell is erased where an object rubs the table over it —
//! the object's geom touching the table inside the cell, pressed down with some force, and
//! sliding. Lying on the smudge erases nothing, nor does passing over it in the air.

use mujoco_rs::prelude::*;
use nalgebra::{Matrix3, Vector3};

use crate::model::{SceneData, SceneIndex};

/// Least normal force of a rub (N): a light touch moves dust, not a smudge.
pub const ERASE_FORCE_N: f64 = 0.5;
/// Least sliding speed of a rub (m/s).
pub const RUB_SPEED_M_S: f64 = 0.002;

/// The smudge's cells and which are wiped away.
#[derive(Debug, Clone)]
pub struct Smudge {
    /// Cell centres (scene frame).
    cells: Vec<Vector3<f64>>,
    erased: u64,
}

impl Smudge {
    /// The smudge of the scene (None when the world has none); `data` at its start.
    pub fn new(data: &SceneData, index: &SceneIndex) -> Option<Self> {
        let geoms = index.smudge.as_ref()?;
        let cells = geoms
            .iter()
            .map(|&g| Vector3::from(data.geom_xpos()[g]))
            .collect();
        Some(Self { cells, erased: 0 })
    }

    /// The cells erased so far (bit k: cell k).
    pub fn erased(&self) -> u64 {
        self.erased
    }

    /// Erases the cells under every object geom that rubs the table in this state.
    pub fn rub(&mut self, data: &SceneData, index: &SceneIndex) {
        let model = data.model();
        for (i, c) in data.contact().iter().enumerate() {
            let (g1, g2) = (c.geom1 as usize, c.geom2 as usize);
            let geom = if g1 == index.table {
                g2
            } else if g2 == index.table {
                g1
            } else {
                continue;
            };
            let body = model.geom_bodyid()[geom] as usize;
            let Some(object) = index.object_of(model, body) else {
                continue;
            };
            let v = &data.qvel()[object.dof..object.dof + 3];
            let sliding = v[0].hypot(v[1]) >= RUB_SPEED_M_S;
            if !sliding || data.contact_force(i)[0].abs() < ERASE_FORCE_N {
                continue;
            }
            for (k, cell) in self.cells.iter().enumerate() {
                if self.erased & (1 << k) == 0 && covers(data, geom, cell) {
                    self.erased |= 1 << k;
                }
            }
        }
    }
}

/// Whether geom `geom`'s footprint on the table covers the point `p` (scene frame): inside a
/// box's sides in its own frame, or within another primitive's radius of its axis.
fn covers(data: &SceneData, geom: usize, p: &Vector3<f64>) -> bool {
    let model = data.model();
    let centre = Vector3::from(data.geom_xpos()[geom]);
    let rotation = Matrix3::from_row_slice(&data.geom_xmat()[geom]);
    let local = rotation.transpose() * (p - centre);
    let size = model.geom_size()[geom];
    if model.geom_type()[geom] as i32 == MjtGeom::mjGEOM_BOX as i32 {
        local.x.abs() <= size[0] && local.y.abs() <= size[1]
    } else {
        local.xy().norm() <= size[0]
    }
}
