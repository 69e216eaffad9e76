//! The weight-free localiser: finds the keyframe's object in a live RGB-D frame without a
//! given mask and without model weights — remove the support plane, cluster what stands on
//! it, and pick the cluster whose colour and size best match the keyframe's object.

use nalgebra::{Point3, Vector3};
use osil_shared::camera::CameraIntrinsics;
use osil_shared::field::{count_in_range, in_range, FieldError};
use osil_shared::frame::{Mask, RgbdFrame};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use super::signature::{colour_bin, TargetSignature};
use super::{KeyframeObject, LocalizeError, PreparedTarget, TargetLocalizer};
use crate::cloud::components::{grid_components, Connectivity};
use crate::cloud::{valid_depth, DepthFilter};

/// Scanned points each support-plane hypothesis is counted on.
const PLANE_SAMPLE: usize = 2000;
/// A flat target's pixels lie within this of the support plane (m).
const FLAT_BAND_M: f64 = 0.012;
/// A pixel belongs to a flat target when its colour bin holds at least this share of the
/// target's colours.
const FLAT_COLOUR_SHARE: f64 = 0.1;

/// Settings of the weight-free localiser.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocalizeParams {
    /// Pixel stride of the scene scan (2 = every other row and column).
    pub stride: u32,
    /// Points within this distance of the support plane belong to it (m).
    pub plane_inlier_m: f64,
    /// Plane hypotheses tried.
    pub plane_iterations: usize,
    /// Neighbouring pixels whose depths differ by more than this are not connected (m).
    pub cluster_jump_m: f64,
    /// Smallest cluster considered, in scanned pixels.
    pub min_cluster_pixels: usize,
    /// Seed of the plane search.
    pub seed: u64,
    /// A cluster less similar to the target than this (colour overlap × size agreement) is
    /// not the target: better "target lost" than aligning to another object.
    pub min_similarity: f64,
}

impl Default for LocalizeParams {
    fn default() -> Self {
        Self {
            stride: 2,
            plane_inlier_m: 0.006,
            plane_iterations: 150,
            cluster_jump_m: 0.012,
            min_cluster_pixels: 40,
            seed: 5,
            min_similarity: 0.35,
        }
    }
}

impl LocalizeParams {
    /// A stride, distances and counts the scan can run with, a similarity that is a share.
    pub(crate) fn check(&self) -> Result<(), FieldError> {
        count_in_range("stride", self.stride as usize, 1, 16)?;
        in_range("plane_inlier_m", self.plane_inlier_m, 1e-4, 0.1, " m")?;
        count_in_range("plane_iterations", self.plane_iterations, 1, 100_000)?;
        in_range("cluster_jump_m", self.cluster_jump_m, 1e-4, 0.5, " m")?;
        count_in_range("min_cluster_pixels", self.min_cluster_pixels, 1, 10_000_000)?;
        in_range("min_similarity", self.min_similarity, 0.0, 1.0, "")
    }
}

/// The weight-free localiser: support plane, clusters, best colour and size match.
#[derive(Debug, Clone)]
pub struct GeometricLocalizer {
    /// Settings.
    pub params: LocalizeParams,
    /// Which depth readings are valid.
    pub depth: DepthFilter,
}

/// A plane `n·p + d = 0` with `n` pointing towards the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// Unit normal `n`.
    pub normal: Vector3<f64>,
    /// Offset `d`.
    pub offset: f64,
}

impl Plane {
    /// Signed distance of `p` from the plane, positive on the normal's side.
    pub fn height(&self, p: &Point3<f64>) -> f64 {
        self.normal.dot(&p.coords) + self.offset
    }

    /// The plane in another frame: `to` maps this frame's points into it.
    pub fn transformed(&self, to: &nalgebra::Isometry3<f64>) -> Self {
        let normal = to.rotation * self.normal;
        let on = to * Point3::from(-self.offset * self.normal);
        Self {
            normal,
            offset: -normal.dot(&on.coords),
        }
    }
}

/// One scanned pixel.
struct Scan {
    u: u32,
    v: u32,
    point: Point3<f64>,
}

/// The objects standing on the support plane, as clusters of scanned pixels.
pub struct Scene {
    stride: u32,
    width: u32,
    height: u32,
    clusters: Vec<Vec<usize>>,
    scans: Vec<Scan>,
    plane: Option<Plane>,
    plane_inlier_m: f64,
    /// For clusters of a flat target's colours on the plane (not of what stands on it): per
    /// colour bin, whether it is one of the target's.
    flat_colours: Option<Vec<bool>>,
}

impl GeometricLocalizer {
    fn fit_plane(&self, scans: &[Scan]) -> Option<Plane> {
        let mut rng = SmallRng::seed_from_u64(self.params.seed);
        // Hypotheses are counted on a fixed random sample of the scan: the same ranking at a
        // fraction of the cost of counting every pixel.
        let sample: Vec<&Scan> = (0..PLANE_SAMPLE.min(scans.len()))
            .map(|_| &scans[rng.random_range(0..scans.len())])
            .collect();
        let mut best: Option<(usize, Plane)> = None;
        for _ in 0..self.params.plane_iterations {
            let pick = |rng: &mut SmallRng| scans[rng.random_range(0..scans.len())].point;
            let (a, b, c) = (pick(&mut rng), pick(&mut rng), pick(&mut rng));
            let n = (b - a).cross(&(c - a));
            if n.norm() < 1e-9 {
                continue;
            }
            let mut normal = n.normalize();
            if normal.dot(&a.coords) > 0.0 {
                normal = -normal;
            }
            let plane = Plane {
                normal,
                offset: -normal.dot(&a.coords),
            };
            let inliers = sample
                .iter()
                .filter(|s| plane.height(&s.point).abs() < self.params.plane_inlier_m)
                .count();
            if best.as_ref().is_none_or(|(n, _)| inliers > *n) {
                best = Some((inliers, plane));
            }
        }
        // A support plane holds a good share of the view.
        best.filter(|(n, _)| *n * 5 >= sample.len()).map(|(_, p)| p)
    }

    /// Scans the frame: support plane and the clusters of what stands on it.
    pub fn scene(
        &self,
        live: &RgbdFrame,
        camera: &CameraIntrinsics,
    ) -> Result<Scene, LocalizeError> {
        self.scan(live, camera, None, None)
    }

    /// The frame's support plane, if one holds a good share of the view.
    pub fn support_plane(
        &self,
        live: &RgbdFrame,
        camera: &CameraIntrinsics,
    ) -> Result<Option<Plane>, LocalizeError> {
        Ok(self.scan(live, camera, None, None)?.plane)
    }

    /// [`Self::scene`] on a support plane known beforehand (in the camera frame): where the
    /// target fills the view, its own floor would pass for the support.
    pub fn scene_on(
        &self,
        live: &RgbdFrame,
        camera: &CameraIntrinsics,
        plane: &Plane,
    ) -> Result<Scene, LocalizeError> {
        self.scan(live, camera, None, Some(*plane))
    }

    /// [`Self::flat_scene`] on a support plane known beforehand.
    pub fn flat_scene_on(
        &self,
        live: &RgbdFrame,
        camera: &CameraIntrinsics,
        target: &TargetSignature,
        plane: &Plane,
    ) -> Result<Scene, LocalizeError> {
        self.scan(live, camera, Some(target), Some(*plane))
    }

    /// Scans the frame for a flat target (a smudge, a coaster, a sheet): clusters of pixels
    /// on or near the support plane whose colours the target shows, connected in the image.
    pub fn flat_scene(
        &self,
        live: &RgbdFrame,
        camera: &CameraIntrinsics,
        target: &TargetSignature,
    ) -> Result<Scene, LocalizeError> {
        self.scan(live, camera, Some(target), None)
    }

    /// Every `stride`-th pixel's point where the depth is valid.
    fn scan_depth(&self, live: &RgbdFrame, camera: &CameraIntrinsics) -> Vec<Scan> {
        let (width, height) = live.dimensions();
        let s = self.params.stride.max(1) as usize;
        let mut scans = Vec::new();
        for v in (0..height).step_by(s) {
            for u in (0..width).step_by(s) {
                if let Some(z) = valid_depth(live, camera, &self.depth, u, v) {
                    scans.push(Scan {
                        u,
                        v,
                        point: camera.back_project(f64::from(u), f64::from(v), z),
                    });
                }
            }
        }
        scans
    }

    /// The scene in `live`: its scan, the support plane (`known_plane`, or fitted), and the
    /// clusters of what stands on it — or, for a `flat` target, of its colours on it.
    fn scan(
        &self,
        live: &RgbdFrame,
        camera: &CameraIntrinsics,
        flat: Option<&TargetSignature>,
        known_plane: Option<Plane>,
    ) -> Result<Scene, LocalizeError> {
        let (width, height) = live.dimensions();
        let s = self.params.stride.max(1);
        let scans = self.scan_depth(live, camera);
        if scans.len() < 100 {
            return Err(LocalizeError::TooLittleDepth { found: scans.len() });
        }
        let plane = known_plane.or_else(|| self.fit_plane(&scans));
        let height_of = |p: &Point3<f64>| plane.map_or(f64::INFINITY, |pl| pl.height(p));
        let colour_of = |sc: &Scan| live.color.get_pixel(sc.u, sc.v).0;
        let flat_colours: Option<Vec<bool>> = flat.map(|target| {
            target
                .histogram
                .iter()
                .map(|&h| h >= FLAT_COLOUR_SHARE)
                .collect()
        });
        let keep = |sc: &Scan| match &flat_colours {
            None => height_of(&sc.point) > self.params.plane_inlier_m,
            Some(colours) => {
                height_of(&sc.point).abs() < FLAT_BAND_M && colours[colour_bin(&colour_of(sc))]
            }
        };
        let (gw, gh) = (width.div_ceil(s) as usize, height.div_ceil(s) as usize);
        let mut grid = vec![usize::MAX; gw * gh];
        for (i, sc) in scans.iter().enumerate() {
            if keep(sc) {
                grid[(sc.v / s) as usize * gw + (sc.u / s) as usize] = i;
            }
        }
        let connected = |i: usize, j: usize| {
            flat.is_some()
                || (scans[j].point.z - scans[i].point.z).abs() < self.params.cluster_jump_m
        };
        let mut clusters = components(&grid, gw, gh, connected);
        clusters.retain(|c| c.len() >= self.params.min_cluster_pixels);
        Ok(Scene {
            stride: s,
            width,
            height,
            clusters,
            scans,
            plane,
            plane_inlier_m: self.params.plane_inlier_m,
            flat_colours,
        })
    }
}

/// Connected components of the occupied cells of a `gw`×`gh` grid of scan indices
/// (`usize::MAX` = empty), 8-connected where `connected` agrees; each as its scan indices.
fn components(
    grid: &[usize],
    gw: usize,
    gh: usize,
    connected: impl Fn(usize, usize) -> bool,
) -> Vec<Vec<usize>> {
    grid_components(
        gw,
        gh,
        Connectivity::Eight,
        |cell| grid[cell] != usize::MAX,
        |a, b| connected(grid[a], grid[b]),
    )
    .into_iter()
    .map(|cells| cells.into_iter().map(|cell| grid[cell]).collect())
    .collect()
}

impl Scene {
    /// Number of object clusters found.
    pub fn len(&self) -> usize {
        self.clusters.len()
    }

    /// Whether no object stands on the plane.
    pub fn is_empty(&self) -> bool {
        self.clusters.is_empty()
    }

    /// The signature of cluster `k` in `frame`.
    pub fn signature(&self, k: usize, frame: &RgbdFrame) -> TargetSignature {
        let points: Vec<Point3<f64>> = self.clusters[k]
            .iter()
            .map(|&i| self.scans[i].point)
            .collect();
        let colors: Vec<[u8; 3]> = self.clusters[k]
            .iter()
            .map(|&i| frame.color.get_pixel(self.scans[i].u, self.scans[i].v).0)
            .collect();
        TargetSignature::of(&points, &colors)
    }

    /// The cluster whose centre is nearest the image centre (the keyframe's subject when no
    /// source mask is given).
    pub fn most_central(&self) -> Option<usize> {
        let (cx, cy) = (f64::from(self.width) / 2.0, f64::from(self.height) / 2.0);
        (0..self.clusters.len()).min_by(|&a, &b| {
            let d = |k: usize| {
                let n = self.clusters[k].len() as f64;
                let (su, sv) = self.clusters[k].iter().fold((0.0, 0.0), |(su, sv), &i| {
                    (
                        su + f64::from(self.scans[i].u),
                        sv + f64::from(self.scans[i].v),
                    )
                });
                (su / n - cx).powi(2) + (sv / n - cy).powi(2)
            };
            d(a).total_cmp(&d(b))
        })
    }

    /// The cluster with a scanned pixel nearest pixel (u, v), if one lies within
    /// `radius_px` of it.
    pub fn cluster_at(&self, u: u32, v: u32, radius_px: u32) -> Option<usize> {
        let r2 = i64::from(radius_px).pow(2);
        self.clusters
            .iter()
            .enumerate()
            .filter_map(|(k, members)| {
                members
                    .iter()
                    .map(|&i| {
                        let sc = &self.scans[i];
                        (i64::from(sc.u) - i64::from(u)).pow(2)
                            + (i64::from(sc.v) - i64::from(v)).pow(2)
                    })
                    .min()
                    .filter(|&d| d <= r2)
                    .map(|d| (k, d))
            })
            .min_by_key(|&(_, d)| d)
            .map(|(k, _)| k)
    }

    /// Whether cluster `k` has a scanned point within `reach_m` of `point` (camera frame): the
    /// cluster nearest a pixel in the image may be a body far in front of what the pixel shows.
    pub fn reaches(&self, k: usize, point: &Point3<f64>, reach_m: f64) -> bool {
        self.clusters[k]
            .iter()
            .any(|&i| (self.scans[i].point - point).norm() <= reach_m)
    }

    /// Whether cluster `k` reaches the image border.
    pub fn touches_border(&self, k: usize) -> bool {
        let s = self.stride;
        self.clusters[k].iter().any(|&i| {
            let sc = &self.scans[i];
            sc.u < s || sc.v < s || sc.u + 2 * s > self.width || sc.v + 2 * s > self.height
        })
    }

    /// Full-resolution mask of cluster `k`: each scanned pixel's block, less what lies on
    /// the plane or has no valid depth.
    pub fn mask(
        &self,
        k: usize,
        frame: &RgbdFrame,
        camera: &CameraIntrinsics,
        depth: &DepthFilter,
    ) -> Mask {
        let mut mask = Mask::empty(self.width, self.height);
        // Block by block, a flat target's edge would be jagged by the stride: its pixels are
        // those of its colours in and around its blocks.
        let grow = if self.flat_colours.is_some() {
            self.stride
        } else {
            0
        };
        for &i in &self.clusters[k] {
            let sc = &self.scans[i];
            for v in sc.v.saturating_sub(grow)..(sc.v + self.stride + grow).min(self.height) {
                for u in sc.u.saturating_sub(grow)..(sc.u + self.stride + grow).min(self.width) {
                    let Some(z) = valid_depth(frame, camera, depth, u, v) else {
                        continue;
                    };
                    if (z - sc.point.z).abs() > 0.02 {
                        continue;
                    }
                    let keep = match &self.flat_colours {
                        Some(colours) => colours[colour_bin(&frame.color.get_pixel(u, v).0)],
                        None => {
                            let p = camera.back_project(f64::from(u), f64::from(v), z);
                            self.plane
                                .is_none_or(|pl| pl.height(&p) > self.plane_inlier_m)
                        }
                    };
                    if keep {
                        mask.pixels[(v * self.width + u) as usize] = true;
                    }
                }
            }
        }
        mask
    }
}

/// The geometric localiser primed with a signature.
struct SignatureTarget<'s> {
    localizer: &'s GeometricLocalizer,
    signature: TargetSignature,
}

impl TargetLocalizer for GeometricLocalizer {
    fn prepare<'s>(
        &'s self,
        keyframe: &KeyframeObject,
    ) -> Result<Box<dyn PreparedTarget + 's>, LocalizeError> {
        Ok(Box::new(SignatureTarget {
            localizer: self,
            signature: keyframe.signature.clone(),
        }))
    }
}

impl PreparedTarget for SignatureTarget<'_> {
    fn localize(&self, live: &RgbdFrame, camera: &CameraIntrinsics) -> Result<Mask, LocalizeError> {
        self.localizer.localize(&self.signature, live, camera)
    }
}

impl GeometricLocalizer {
    /// The live frame's mask of the object that `target` describes.
    pub fn localize(
        &self,
        target: &TargetSignature,
        live: &RgbdFrame,
        camera: &CameraIntrinsics,
    ) -> Result<Mask, LocalizeError> {
        let scene = self.scene(live, camera)?;
        match self.pick(&scene, target, live, camera) {
            // A flat target (a smudge, a coaster seen from above) does not stand out of the
            // plane: look for its colours on it.
            Err(_) if target.is_flat() => {
                let flat = self.flat_scene(live, camera, target)?;
                self.pick(&flat, target, live, camera)
            }
            found => found,
        }
    }
}

impl GeometricLocalizer {
    /// The mask of the cluster of `scene` most like `target`, or why there is none.
    fn pick(
        &self,
        scene: &Scene,
        target: &TargetSignature,
        live: &RgbdFrame,
        camera: &CameraIntrinsics,
    ) -> Result<Mask, LocalizeError> {
        // An object wholly in view is judged by colour and size; one cut off by the image
        // border only by colour (its visible size is not its size), and only when no whole
        // object matches: it shows where to look, not how to register.
        let best_of = |cut_off: bool| {
            (0..scene.len())
                .filter(|&k| scene.touches_border(k) == cut_off)
                .map(|k| {
                    let sig = scene.signature(k, live);
                    (k, target.similarity_in_view(&sig, cut_off))
                })
                .max_by(|a, b| a.1.total_cmp(&b.1))
        };
        let candidates = [best_of(false), best_of(true)];
        let best = candidates
            .into_iter()
            .flatten()
            .find(|b| b.1 >= self.params.min_similarity)
            .ok_or_else(|| {
                let seen = candidates.into_iter().flatten().map(|b| b.1).fold(0.0, f64::max);
                if scene.is_empty() {
                    LocalizeError::TargetLost {
                        why: "no object stands on the support plane in the live frame".into(),
                    }
                } else {
                    LocalizeError::TargetLost {
                        why: format!(
                            "the likeliest of {} objects in view has similarity {seen:.2} (below {})",
                            scene.len(),
                            self.params.min_similarity
                        ),
                    }
                }
            })?;
        Ok(scene.mask(best.0, live, camera, &self.depth))
    }
}
