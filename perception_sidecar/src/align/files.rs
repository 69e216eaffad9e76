//! The alignment on files (`perception_sidecar align`): a keyframe view and a live view of the
//! target object as RGB-D frames on disk, each with its mask or without (then the keyframe's
//! object is the most central one standing on the support plane, and the live one is found by
//! the configured localiser).

use std::path::Path;
use std::time::Instant;

use osil_shared::camera::CameraIntrinsics;
use osil_shared::config::load_toml;
use osil_shared::frame::{load_mask, stem_paths, Mask, RgbdFrame};

use super::pipeline::{align_live, AlignConfig, Alignment, LiveTarget, PreparedKeyframe, Prior};
use super::AlignError;
use crate::localize::geometric::GeometricLocalizer;
use crate::localize::{KeyframeObject, PreparedTarget, TargetLocalizer};
use crate::models::runtime::SessionTime;

/// The files of one alignment.
#[derive(Debug, Clone, Copy)]
pub struct AlignFiles<'a> {
    /// `camera.json`.
    pub camera: &'a Path,
    /// The keyframe's stem (`STEM.color.png`, `STEM.depth.png`).
    pub keyframe: &'a Path,
    /// The live view's stem.
    pub live: &'a Path,
    /// The keyframe object's mask, if given.
    pub keyframe_mask: Option<&'a Path>,
    /// The live object's mask, if given.
    pub live_mask: Option<&'a Path>,
    /// The alignment config (defaults without it).
    pub config: Option<&'a Path>,
}

/// An alignment of files, with the time each step took (ms).
#[derive(Debug, Clone, Copy)]
pub struct FileAlignment {
    /// The alignment.
    pub alignment: Alignment,
    /// Reading the files.
    pub load_ms: f64,
    /// The keyframe's keypoints and the localiser's preparation.
    pub keyframe_ms: f64,
    /// All of it.
    pub total_ms: f64,
    /// What the localiser's models took of it (none without a neural localiser).
    pub models: SessionTime,
}

/// Aligns the live view of `files` to its keyframe.
///
/// Long because it is the command's three steps in order — read and check the inputs,
/// prepare the keyframe, align the live view — each timed; split, every step would hand the
/// next its loaded frames, masks and config.
pub fn align_files(files: &AlignFiles) -> Result<FileAlignment, AlignError> {
    let t0 = Instant::now();
    // 1. Read and check the inputs.
    let config: AlignConfig = match files.config {
        Some(p) => load_toml(p)?,
        None => AlignConfig::default(),
    };
    let camera = CameraIntrinsics::load(files.camera)?;
    let keyframe = load_frame(files.keyframe, &camera)?;
    let live = load_frame(files.live, &camera)?;
    let keyframe_mask = match files.keyframe_mask {
        Some(p) => load_mask(p, camera.width, camera.height)?,
        None => central_object(&keyframe, files.keyframe, &camera, &config)?,
    };
    let live_mask = files
        .live_mask
        .map(|p| load_mask(p, camera.width, camera.height))
        .transpose()?;
    let t_loaded = Instant::now();
    // 2. The keyframe's keypoints; the localiser primed with its object unless a live mask
    //    is given.
    let (keyframe_color, _) = stem_paths(files.keyframe);
    let (live_color, _) = stem_paths(files.live);
    let keyframe_name = files.keyframe_mask.unwrap_or(&keyframe_color);
    let prepared =
        PreparedKeyframe::new(&keyframe, &camera, &keyframe_mask, &config, keyframe_name)?;
    let localizer = match live_mask {
        Some(_) => None,
        None => Some(config.build_localizer()?),
    };
    let keyframe_object = KeyframeObject {
        frame: &keyframe,
        mask: &keyframe_mask,
        camera: &camera,
        signature: &prepared.signature,
    };
    let target = localizer
        .as_ref()
        .map(|l| prime(l.as_ref(), &keyframe_object, keyframe_name))
        .transpose()?;
    let t_keyframe = Instant::now();
    // 3. The live view aligned to it.
    let live_target = match (&live_mask, &target) {
        (Some(m), _) => LiveTarget::Mask(m),
        (None, Some(t)) => LiveTarget::Localize(t.as_ref()),
        (None, None) => unreachable!("a localiser is built when no live mask is given"),
    };
    let live_name = files.live_mask.unwrap_or(&live_color);
    let alignment = align_live(
        &prepared,
        &live,
        &camera,
        live_target,
        &Prior::default(),
        &config,
        live_name,
    )?;
    let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
    drop(target);
    Ok(FileAlignment {
        alignment,
        load_ms: ms(t0, t_loaded),
        keyframe_ms: ms(t_loaded, t_keyframe),
        total_ms: ms(t0, Instant::now()),
        models: localizer.map(|l| l.model_time()).unwrap_or_default(),
    })
}

/// `localizer` primed with the keyframe's object (named `file` in errors).
fn prime<'l>(
    localizer: &'l dyn TargetLocalizer,
    object: &KeyframeObject,
    file: &Path,
) -> Result<Box<dyn PreparedTarget + 'l>, AlignError> {
    localizer
        .prepare(object)
        .map_err(|source| AlignError::Keyframe {
            file: file.to_path_buf(),
            source,
        })
}

/// The frame at `stem`, which must have the camera's size.
fn load_frame(stem: &Path, camera: &CameraIntrinsics) -> Result<RgbdFrame, AlignError> {
    let frame = RgbdFrame::load(stem)?;
    if frame.dimensions() != (camera.width, camera.height) {
        return Err(AlignError::SizeMismatch {
            file: stem_paths(stem).0,
            found: frame.dimensions(),
            expected: (camera.width, camera.height),
        });
    }
    Ok(frame)
}

/// Without a keyframe mask, the keyframe's object is the most central one standing on the
/// support plane, whichever localiser then finds it in the live view (`stem` names the
/// frame in errors).
pub fn central_object(
    frame: &RgbdFrame,
    stem: &Path,
    camera: &CameraIntrinsics,
    config: &AlignConfig,
) -> Result<Mask, AlignError> {
    let (color, _) = stem_paths(stem);
    let finder = GeometricLocalizer {
        params: config.localize,
        depth: config.keypoints.depth,
    };
    let scene = finder
        .scene(frame, camera)
        .map_err(|e| AlignError::NoKeyframeObject {
            file: color.clone(),
            why: e.to_string(),
        })?;
    let k = scene
        .most_central()
        .ok_or_else(|| AlignError::NoKeyframeObject {
            file: color,
            why: "no object stands on the support plane".into(),
        })?;
    Ok(scene.mask(k, frame, camera, &config.keypoints.depth))
}
