//! The target's mask in a keyframe without annotation: the tool-centre point at the moment of
//! the interaction, projected into the keyframe (whose camera pose the demo records), lands on
//! the object the hand went for; the object there is segmented by what stands on the support
//! plane (or, for a flat target, by its colour on the plane).
//!
//! An object that the demonstration moved earlier (a block stacked on another) is a body of
//! its own even where it touches what it stands on: when the seed shows the colour of such an
//! object, the mask keeps only that colour.

use nalgebra::Point3;
use osil_shared::camera::CameraIntrinsics;
use serde::Serialize;

use osil_shared::frame::{Mask, RgbdFrame};

use crate::cloud::{valid_depth, DepthFilter};
use crate::localize::geometric::{GeometricLocalizer, LocalizeParams, Plane};
use crate::localize::signature::TargetSignature;

/// How far from the target point's projection the seed may be moved to get off an occluder
/// (pixels).
const SEED_SEARCH_PX: i64 = 150;
/// The nearest depth a RealSense D400 reads (m).
const SENSOR_MIN_DEPTH_M: f64 = 0.1;
/// How far below the interaction point the support is looked for (m), and in what steps.
const PROBE_DEPTH_M: f64 = 0.2;
/// See [`PROBE_DEPTH_M`].
const PROBE_STEP_M: f64 = 0.002;
/// A probe point is on the surface seen there when the reading is at most this farther than
/// it (m) (and at most `OCCLUDER_M` nearer).
const SURFACE_BEHIND_M: f64 = 0.005;
/// The seed shows a surface at most this much nearer than the target point (m): the point
/// may lie inside the object (between the fingers that closed on it).
const ANCHOR_NEARER_M: f64 = 0.05;
/// … and at most this much farther.
const ANCHOR_BEHIND_M: f64 = 0.02;
/// A reading this much nearer than the projected point is something in front of it (m).
const OCCLUDER_M: f64 = 0.02;
/// Half-size of the patch around the seed whose colour is the seed's (pixels).
const SEED_PATCH_PX: i64 = 4;
/// Two colours are the same object's when their chromaticities differ by less than this
/// (shading changes brightness, not chromaticity).
const SAME_CHROMA: f64 = 0.05;
/// Outline pixels are checked for occluders this far outside the mask (pixels).
const OCCLUSION_REACH_PX: i64 = 4;
/// A pixel without a reading is part of an unread patch when every pixel this near it lacks
/// one too (pixels).
const NO_READING_PATCH_PX: i64 = 2;

/// The object found at the interaction point.
#[derive(Debug, Clone)]
pub struct Segmentation {
    /// Its mask.
    pub mask: Mask,
    /// The pixel it was grown from.
    pub seed: [u32; 2],
    /// Whether it was found by colour on the support plane (a flat target).
    pub flat: bool,
    /// Whether it was cut down to the seed's chromaticity (its colour is that of an object
    /// moved earlier, which may stand on or touch an object of another colour).
    pub restricted_to_colour: bool,
    /// Its mean colour.
    pub colour: [u8; 3],
    /// Share of its outline next to something nearer the camera (the held object).
    pub occluded_outline: f64,
}

/// Evidence of one segmentation, for `evidence.json`.
#[derive(Debug, Clone, Serialize)]
pub struct SegmentationEvidence {
    /// The seed pixel.
    pub seed: [u32; 2],
    /// Mask pixels.
    pub pixels: usize,
    /// Found by colour on the plane.
    pub flat: bool,
    /// Cut down to the seed's colour.
    pub restricted_to_colour: bool,
    /// Mean colour.
    pub colour: [u8; 3],
    /// Share of the outline next to a nearer surface.
    pub occluded_outline: f64,
}

impl Segmentation {
    /// What to write down about it.
    pub fn evidence(&self) -> SegmentationEvidence {
        SegmentationEvidence {
            seed: self.seed,
            pixels: self.mask.count(),
            flat: self.flat,
            restricted_to_colour: self.restricted_to_colour,
            colour: self.colour,
            occluded_outline: self.occluded_outline,
        }
    }
}

/// The localiser the planner segments with: a fine support plane (the demonstrator's views
/// are close and still), and depth down to the sensor's own minimum (the hand may bring the
/// target nearer than the alignment's hand-exclusion distance, and the whole of it must be
/// seen to judge whether it is in view).
pub fn planner_localizer() -> GeometricLocalizer {
    GeometricLocalizer {
        params: LocalizeParams {
            plane_inlier_m: 0.003,
            ..LocalizeParams::default()
        },
        depth: DepthFilter {
            min_m: SENSOR_MIN_DEPTH_M,
            ..DepthFilter::default()
        },
    }
}

/// Segments the keyframe `frame` at `anchor` (a point on or in the target, in the keyframe
/// camera's frame: `inside` it where the fingers closed on it, else on a surface seen) on the
/// support plane `support` (camera frame; fitted to the frame when `None`). `moved` holds the
/// colours of objects the demonstration moved before.
pub fn segment_at(
    frame: &RgbdFrame,
    camera: &CameraIntrinsics,
    anchor: &Point3<f64>,
    inside: bool,
    support: Option<&Plane>,
    moved: &[[u8; 3]],
) -> Result<Segmentation, String> {
    let localizer = planner_localizer();
    let depth = localizer.depth;
    let seed = seed_pixel(
        frame,
        camera,
        &depth,
        anchor,
        &SeedBand::around(inside, support),
    )?;
    let (mut mask, flat) = object_at(frame, camera, seed, support)?;
    let seed_colour = mean_colour(frame, &mask, Some(seed)).ok_or_else(|| {
        format!(
            "the object at pixel ({}, {}) has no pixels",
            seed[0], seed[1]
        )
    })?;
    let restricted_to_colour = moved.iter().any(|c| same_colour(c, &seed_colour));
    if restricted_to_colour {
        for (i, px) in mask.pixels.iter_mut().enumerate() {
            let (u, v) = (i as u32 % mask.width, i as u32 / mask.width);
            *px = *px && same_colour(&frame.color.get_pixel(u, v).0, &seed_colour);
        }
    }
    let colour = mean_colour(frame, &mask, None).unwrap_or(seed_colour);
    let occluded_outline = occluded_outline(frame, camera, &mask);
    Ok(Segmentation {
        mask,
        seed,
        flat,
        restricted_to_colour,
        colour,
        occluded_outline,
    })
}

/// The mask of the object the seed pixel shows — what stands on the support plane there,
/// else the region of its colour on the plane — and whether it is the latter (a flat target).
fn object_at(
    frame: &RgbdFrame,
    camera: &CameraIntrinsics,
    seed: [u32; 2],
    support: Option<&Plane>,
) -> Result<(Mask, bool), String> {
    let localizer = planner_localizer();
    let depth = localizer.depth;
    let radius = 3 * localizer.params.stride;
    let scene = match support {
        Some(plane) => localizer.scene_on(frame, camera, plane),
        None => localizer.scene(frame, camera),
    }
    .map_err(|e| e.to_string())?;
    // What the seed shows: the cluster found near it in the image must reach it in space (an
    // object held above a flat target lies beside it in the image, far in front of it).
    let seen = valid_depth(frame, camera, &depth, seed[0], seed[1])
        .map(|z| camera.back_project(f64::from(seed[0]), f64::from(seed[1]), z));
    let standing = scene
        .cluster_at(seed[0], seed[1], radius)
        .filter(|&k| seen.is_none_or(|p| scene.reaches(k, &p, OCCLUDER_M)));
    Ok(match standing {
        Some(k) => (scene.mask(k, frame, camera, &depth), false),
        None => {
            let patch = patch_signature(frame, camera, &depth, seed);
            let flat = match support {
                Some(plane) => localizer.flat_scene_on(frame, camera, &patch, plane),
                None => localizer.flat_scene(frame, camera, &patch),
            }
            .map_err(|e| e.to_string())?;
            let k = flat.cluster_at(seed[0], seed[1], radius).ok_or_else(|| {
                format!(
                    "nothing stands on the support plane at pixel ({}, {}) and its colour forms no region",
                    seed[0], seed[1]
                )
            })?;
            (flat.mask(k, frame, camera, &depth), true)
        }
    })
}

/// The first visible surface on the way down from `point` along `down` (both in the camera
/// frame), as the point seen there: where the hand released a thing, pressed or wiped, the
/// target is the support below its tool-centre point. A reading nearer than `depth` reads is
/// the held object (an eraser held flat fills the view below the hand), never that surface.
pub fn surface_below(
    frame: &RgbdFrame,
    camera: &CameraIntrinsics,
    depth: &DepthFilter,
    point: &Point3<f64>,
    down: &nalgebra::Vector3<f64>,
) -> Option<Point3<f64>> {
    let (w, h) = frame.dimensions();
    let steps = (PROBE_DEPTH_M / PROBE_STEP_M) as usize;
    (0..=steps).find_map(|k| {
        let q = point + down * (k as f64 * PROBE_STEP_M);
        let (u, v) = camera.project(&q)?;
        let (u, v) = (u.round(), v.round());
        if u < 0.0 || v < 0.0 || u >= f64::from(w) || v >= f64::from(h) {
            return None;
        }
        let raw = frame.depth.get_pixel(u as u32, v as u32)[0];
        let z = f64::from(raw) * camera.depth_scale;
        (raw > 0 && z >= depth.min_m && z >= q.z - OCCLUDER_M && z <= q.z + SURFACE_BEHIND_M)
            .then(|| camera.back_project(u, v, z))
    })
}

/// Which surfaces a seed may lie on, around the anchor.
struct SeedBand<'a> {
    /// How much nearer than the anchor the surface may be (m): [`ANCHOR_NEARER_M`] for a point
    /// inside the object, where the fingers closed; [`OCCLUDER_M`] for a surface point, since
    /// anything nearer stands in front of it.
    nearer_m: f64,
    /// For a surface point: the support plane, over which the seed must lie at the anchor's
    /// height (within [`OCCLUDER_M`]). An object held above the target may show a face at the
    /// target's depth when the camera looks at it obliquely, never at its height.
    level_of: Option<&'a Plane>,
}

impl<'a> SeedBand<'a> {
    /// The band around an anchor `inside` the target, or on a surface seen over `support`.
    fn around(inside: bool, support: Option<&'a Plane>) -> Self {
        if inside {
            Self {
                nearer_m: ANCHOR_NEARER_M,
                level_of: None,
            }
        } else {
            Self {
                nearer_m: OCCLUDER_M,
                level_of: support,
            }
        }
    }
}

/// The pixel nearest the projection of `anchor` that shows a surface in `band` around it
/// (and at most [`ANCHOR_BEHIND_M`] farther): off anything in front of it, such as the held
/// object.
fn seed_pixel(
    frame: &RgbdFrame,
    camera: &CameraIntrinsics,
    depth: &DepthFilter,
    anchor: &Point3<f64>,
    band: &SeedBand,
) -> Result<[u32; 2], String> {
    let (w, h) = frame.dimensions();
    let (u, v) = camera
        .project(anchor)
        .filter(|&(u, v)| u >= 0.0 && v >= 0.0 && u < f64::from(w) && v < f64::from(h))
        .ok_or_else(|| {
            format!(
                "the target point ({:.3}, {:.3}, {:.3}) m lies outside the image",
                anchor.x, anchor.y, anchor.z
            )
        })?;
    let (u0, v0) = (u.round() as i64, v.round() as i64);
    let at_anchor = |u: i64, v: i64| {
        u >= 0
            && v >= 0
            && u < i64::from(w)
            && v < i64::from(h)
            && valid_depth(frame, camera, depth, u as u32, v as u32).is_some_and(|z| {
                let level = |plane: &Plane| {
                    let seen = camera.back_project(u as f64, v as f64, z);
                    (plane.height(&seen) - plane.height(anchor)).abs() <= OCCLUDER_M
                };
                z >= anchor.z - band.nearer_m
                    && z <= anchor.z + ANCHOR_BEHIND_M
                    && band.level_of.is_none_or(level)
            })
    };
    for r in 0..=SEED_SEARCH_PX {
        let ring = (-r..=r).flat_map(|d| [(d, -r), (d, r), (-r, d), (r, d)]);
        let best = ring
            .filter(|&(du, dv)| at_anchor(u0 + du, v0 + dv))
            .min_by_key(|&(du, dv)| du * du + dv * dv);
        if let Some((du, dv)) = best {
            return Ok([(u0 + du) as u32, (v0 + dv) as u32]);
        }
    }
    Err(format!(
        "no surface at the target point's depth shows near pixel ({u0}, {v0})"
    ))
}

/// The colour signature of the pixels around `seed`.
fn patch_signature(
    frame: &RgbdFrame,
    camera: &CameraIntrinsics,
    depth: &DepthFilter,
    seed: [u32; 2],
) -> TargetSignature {
    let (w, h) = frame.dimensions();
    let (mut points, mut colours) = (Vec::new(), Vec::new());
    for dv in -SEED_PATCH_PX..=SEED_PATCH_PX {
        for du in -SEED_PATCH_PX..=SEED_PATCH_PX {
            let (u, v) = (i64::from(seed[0]) + du, i64::from(seed[1]) + dv);
            if u < 0 || v < 0 || u >= i64::from(w) || v >= i64::from(h) {
                continue;
            }
            let (u, v) = (u as u32, v as u32);
            if let Some(z) = valid_depth(frame, camera, depth, u, v) {
                points.push(camera.back_project(f64::from(u), f64::from(v), z));
                colours.push(frame.color.get_pixel(u, v).0);
            }
        }
    }
    TargetSignature::of(&points, &colours)
}

/// The mean colour of the mask's pixels (only those near `near`, when given).
fn mean_colour(frame: &RgbdFrame, mask: &Mask, near: Option<[u32; 2]>) -> Option<[u8; 3]> {
    let mut sum = [0.0f64; 3];
    let mut n = 0usize;
    for (i, &px) in mask.pixels.iter().enumerate() {
        let (u, v) = (i as u32 % mask.width, i as u32 / mask.width);
        let close = near.is_none_or(|[su, sv]| {
            (i64::from(u) - i64::from(su)).abs() <= SEED_PATCH_PX
                && (i64::from(v) - i64::from(sv)).abs() <= SEED_PATCH_PX
        });
        if px && close {
            let c = frame.color.get_pixel(u, v).0;
            (0..3).for_each(|k| sum[k] += f64::from(c[k]));
            n += 1;
        }
    }
    (n > 0).then(|| sum.map(|s| (s / n as f64).round() as u8))
}

/// Whether two colours may be one object's: the same chromaticity (shading changes
/// brightness, not chromaticity).
pub fn same_colour(a: &[u8; 3], b: &[u8; 3]) -> bool {
    let chroma = |c: &[u8; 3]| {
        let s = c.iter().map(|&x| f64::from(x)).sum::<f64>().max(1.0);
        c.map(|x| f64::from(x) / s)
    };
    let (ca, cb) = (chroma(a), chroma(b));
    (0..3).map(|k| (ca[k] - cb[k]).powi(2)).sum::<f64>().sqrt() < SAME_CHROMA
}

/// Share of the mask's outline pixels with something in front of them just outside: a
/// reading nearer the camera by `OCCLUDER_M`, or a patch with no reading at all (the held
/// object, nearer than the sensor reads). The thin bands of missing readings beside a depth
/// edge are not patches.
pub fn occluded_outline(frame: &RgbdFrame, camera: &CameraIntrinsics, mask: &Mask) -> f64 {
    let (w, h) = (i64::from(mask.width), i64::from(mask.height));
    let raw = |u: i64, v: i64| {
        let d = frame.depth.get_pixel(u as u32, v as u32)[0];
        (d > 0).then(|| f64::from(d) * camera.depth_scale)
    };
    let inside = |u: i64, v: i64| u >= 0 && v >= 0 && u < w && v < h;
    let r = NO_READING_PATCH_PX;
    let unread_patch = |u: i64, v: i64| {
        (-r..=r)
            .all(|dv| (-r..=r).all(|du| inside(u + du, v + dv) && raw(u + du, v + dv).is_none()))
    };
    let (mut outline, mut hidden) = (0usize, 0usize);
    for v in 0..h {
        for u in 0..w {
            if !mask.get(u as u32, v as u32) {
                continue;
            }
            let edge = [(1, 0), (-1, 0), (0, 1), (0, -1)].iter().any(|&(du, dv)| {
                inside(u + du, v + dv) && !mask.get((u + du) as u32, (v + dv) as u32)
            });
            if !edge {
                continue;
            }
            outline += 1;
            let Some(z) = raw(u, v) else { continue };
            let r = OCCLUSION_REACH_PX;
            let near = (-r..=r).any(|dv| {
                (-r..=r).any(|du| {
                    let (nu, nv) = (u + du, v + dv);
                    inside(nu, nv)
                        && !mask.get(nu as u32, nv as u32)
                        && raw(nu, nv)
                            .map_or_else(|| unread_patch(nu, nv), |nz| nz < z - OCCLUDER_M)
                })
            });
            hidden += usize::from(near);
        }
    }
    if outline == 0 {
        0.0
    } else {
        hidden as f64 / outline as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shading_keeps_an_object_s_colour_and_another_hue_does_not() {
        assert!(same_colour(&[200, 40, 40], &[120, 24, 24]));
        assert!(!same_colour(&[200, 40, 40], &[40, 170, 60]));
        // A white cup and the beige table differ in chromaticity.
        assert!(!same_colour(&[235, 235, 240], &[156, 142, 118]));
        // The shaded inside of a white cup is still the cup; its brown coaster is not.
        assert!(same_colour(&[235, 235, 240], &[80, 80, 84]));
        assert!(!same_colour(&[235, 235, 240], &[120, 70, 40]));
    }
}
