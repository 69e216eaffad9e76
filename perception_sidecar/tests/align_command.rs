//! The `align` command end to end on rendered RGB-D frames of a table scene with a known
//! camera motion, with and without masks, and its refusals of bad input.

use std::path::PathBuf;
use std::process::Command;

use nalgebra::{Isometry3, Point3};
use osil_shared::se3::isometry_from_rows;
use osil_sim::synthetic::{table_keyframe_pose, table_live_pose, three_object_table};
use osil_sim::{DepthModel, Renderer};

/// One alignment, from a view 3 cm and ~8° away, under the D435-like sensor model (noise,
/// 1 mm quantisation, edge holes, dropouts): over ten noise draws the cube's centre lands
/// 0.1–3.4 mm off (two clusters: some draws settle GICP a few millimetres away). The ALIGN
/// loop refines from there; one shot must stay within this.
const SINGLE_SHOT_MM: f64 = 4.0;

struct Fixture {
    dir: PathBuf,
    truth: Isometry3<f64>,
}

/// Renders the keyframe and a live view whose camera moved 3 cm and turned ~8°, through the
/// simulated D435.
fn fixture(name: &str) -> Fixture {
    let dir = std::env::temp_dir().join(format!("osil-align-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cam = osil_shared::camera::CameraIntrinsics::d435_640x480();
    std::fs::write(
        dir.join("camera.json"),
        serde_json::to_string(&cam).unwrap(),
    )
    .unwrap();
    let t_w_kf = table_keyframe_pose();
    let t_w_live = table_live_pose();
    let renderer = Renderer::new(&cam);
    let sensor = DepthModel::default();
    let kf = renderer.render(&three_object_table(), &t_w_kf, &sensor, 1);
    let live = renderer.render(&three_object_table(), &t_w_live, &sensor, 2);
    kf.frame.save(&dir.join("kf")).unwrap();
    live.frame.save(&dir.join("live")).unwrap();
    kf.mask(0).save(&dir.join("kf.mask.png")).unwrap();
    live.mask(0).save(&dir.join("live.mask.png")).unwrap();
    // T_O_cam(keyframe) = T_O_cam(live)·ΔT_cam.
    Fixture {
        dir,
        truth: t_w_live.inverse() * t_w_kf,
    }
}

fn align(f: &Fixture, extra: &[&str]) -> (i32, String, String) {
    let d = |s: &str| f.dir.join(s).display().to_string();
    let out = Command::new(env!("CARGO_BIN_EXE_perception_sidecar"))
        .args([
            "align",
            "--camera",
            &d("camera.json"),
            "--source",
            &d("kf"),
            "--target",
            &d("live"),
            "--json",
        ])
        .args(extra.iter().map(|e| {
            if e.starts_with("--") {
                e.to_string()
            } else {
                d(e)
            }
        }))
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

/// Centre of the red cube in the keyframe camera frame.
fn cube_centre() -> Point3<f64> {
    table_keyframe_pose().inverse() * Point3::new(0.0, 0.0, 0.025)
}

fn check_accurate(f: &Fixture, stdout: &str, centre_mm: f64) -> serde_json::Value {
    let v: serde_json::Value =
        serde_json::from_str(stdout).unwrap_or_else(|e| panic!("{e}: {stdout}"));
    for key in [
        "delta_cam",
        "frobenius",
        "translation_m",
        "rotation_deg",
        "fitness",
        "rmse_m",
        "iterations",
        "source_points",
        "target_points",
        "timing_ms",
    ] {
        assert!(v.get(key).is_some(), "missing `{key}` in {v}");
    }
    let rows: [[f64; 4]; 4] = serde_json::from_value(v["delta_cam"].clone()).unwrap();
    let d = isometry_from_rows(&rows).unwrap();
    let c = cube_centre();
    let dc = (d * c - f.truth * c).norm() * 1e3;
    let dr = d.rotation.angle_to(&f.truth.rotation).to_degrees();
    println!("cube centre off by {dc:.3} mm, rotation by {dr:.3}°");
    assert!(
        dc <= centre_mm && dr <= 1.0,
        "cube centre off by {dc:.3} mm, rotation by {dr:.3}°"
    );
    let frob = v["frobenius"].as_f64().unwrap();
    assert!((frob - osil_shared::se3::frobenius_from_identity(&d)).abs() < 1e-9);
    v
}

#[test]
fn with_both_masks_the_camera_motion_is_recovered() {
    let f = fixture("masks");
    let (code, out, err) = align(
        &f,
        &[
            "--source-mask",
            "kf.mask.png",
            "--target-mask",
            "live.mask.png",
        ],
    );
    assert_eq!(code, 0, "{err}");
    let v = check_accurate(&f, &out, SINGLE_SHOT_MM);
    assert!(v["fitness"].as_f64().unwrap() > 0.8, "{v}");
}

#[test]
fn without_a_target_mask_the_target_is_localised_among_other_objects() {
    let f = fixture("localise");
    let (code, out, err) = align(&f, &["--source-mask", "kf.mask.png"]);
    assert_eq!(code, 0, "{err}");
    check_accurate(&f, &out, SINGLE_SHOT_MM);
}

#[test]
fn without_any_mask_the_central_object_is_aligned() {
    let f = fixture("nomask");
    let (code, out, err) = align(&f, &[]);
    assert_eq!(code, 0, "{err}");
    check_accurate(&f, &out, SINGLE_SHOT_MM);
}

/// An alignment config selecting the neural localiser with the committed stand-in models
/// (`fixtures/make_fixtures.sh`): the colour-feature encoder and the SAM2 exports' I/O.
fn neural_config(f: &Fixture, sam2: &str) -> &'static str {
    let fixtures = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let model = |name: &str| fixtures.join(name).display().to_string();
    let toml = format!(
        "[localizer]\nkind = \"neural\"\n\n[localizer.neural]\nencoder = {:?}\n\n\
         [localizer.neural.sam2]\nencoder = {:?}\ndecoder = {:?}\npad_prompt = {}\n",
        model("tiny_encoder.onnx"),
        model(&format!("tiny_{sam2}encoder.onnx")),
        model(&format!("tiny_{sam2}decoder.onnx")),
        sam2 == "sam2_",
    );
    std::fs::write(f.dir.join("neural.toml"), toml).unwrap();
    "neural.toml"
}

#[test]
fn the_neural_localiser_selected_in_config_finds_the_target_for_both_sam2_exporters() {
    assert!(
        std::env::var_os("ORT_DYLIB_PATH").is_some(),
        "run through scripts/with_onnxruntime.sh (it sets ORT_DYLIB_PATH)"
    );
    let f = fixture("neural");
    // samexporter's names and ONNX Runtime's own (int32 labels, full-size bool masks).
    for sam2 in ["sam2_", "sam2_ort_"] {
        let config = neural_config(&f, sam2);
        let (code, out, err) = align(&f, &["--config", config, "--source-mask", "kf.mask.png"]);
        assert_eq!(code, 0, "{sam2}: {err}");
        check_accurate(&f, &out, SINGLE_SHOT_MM);
    }
}

/// `config/align_mobilesam_dinov2s.toml` with its models where `OSIL_REAL_MODELS` holds them
/// (`scripts/install_real_models.sh`), written beside the fixture.
fn real_weights_config(f: &Fixture) -> &'static str {
    let models = std::env::var("OSIL_REAL_MODELS").expect(
        "set OSIL_REAL_MODELS (run through scripts/with_onnxruntime.sh, which installs them)",
    );
    let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let shipped =
        std::fs::read_to_string(repo.join("config/align_mobilesam_dinov2s.toml")).unwrap();
    let config = shipped
        .replace("\"target/models/", &format!("\"{models}/"))
        .replace("\"models/mobile_sam/", &format!("\"{models}/"));
    std::fs::write(f.dir.join("real_weights.toml"), config).unwrap();
    "real_weights.toml"
}

/// DINOv2-S and MobileSAM on the CPU find the target among the other objects and align it,
/// and the command's time is mostly the models' (printed: the split, and the ratio of the
/// whole command to the models' runs).
#[test]
fn the_real_weights_find_the_target_on_the_cpu() {
    let f = fixture("real-weights");
    let config = real_weights_config(&f);
    let (code, out, err) = align(&f, &["--config", config, "--source-mask", "kf.mask.png"]);
    assert_eq!(code, 0, "{err}");
    let v = check_accurate(&f, &out, SINGLE_SHOT_MM);
    let t = &v["timing_ms"];
    let ms = |k: &str| t[k].as_f64().unwrap();
    assert_eq!(
        t["model_runs"], 4,
        "two feature runs, the SAM encoder, one decoder run: {t}"
    );
    println!(
        "real weights on the CPU: total {:.0} ms = models {:.0} ms (load {:.0}, inference {:.0}) \
         + the rest {:.0} ms; total / inference {:.2}",
        ms("total"),
        ms("model_load") + ms("model_inference"),
        ms("model_load"),
        ms("model_inference"),
        ms("total") - ms("model_load") - ms("model_inference"),
        ms("total") / ms("model_inference")
    );
}

#[test]
fn a_neural_config_without_models_or_with_a_wrong_one_is_refused_by_name() {
    let f = fixture("neural-bad");
    std::fs::write(
        f.dir.join("no_models.toml"),
        "[localizer]\nkind = \"neural\"\n",
    )
    .unwrap();
    assert_refused(
        &f,
        &["--config", "no_models.toml"],
        "no_models.toml",
        "localizer.neural",
    );
    // The dense-feature encoder given as SAM2's decoder: refused listing what was expected.
    let config = neural_config(&f, "sam2_");
    let toml = std::fs::read_to_string(f.dir.join(config)).unwrap();
    let swapped = toml.replace("tiny_sam2_decoder.onnx", "tiny_encoder.onnx");
    std::fs::write(f.dir.join("swapped.toml"), swapped).unwrap();
    let (code, _, err) = align(
        &f,
        &["--config", "swapped.toml", "--source-mask", "kf.mask.png"],
    );
    assert_eq!(code, 2, "{err}");
    for expected in ["tiny_encoder.onnx", "point_coords", "found", "pixel_values"] {
        assert!(err.contains(expected), "`{expected}` in: {err}");
    }
}

fn assert_refused(f: &Fixture, extra: &[&str], file: &str, reason: &str) {
    let (code, out, err) = align(f, extra);
    assert_eq!(code, 2, "stdout {out} stderr {err}");
    assert!(out.is_empty(), "no pose printed: {out}");
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    assert!(
        err.contains(file) && err.contains(reason),
        "expected `{file}` and `{reason}` in: {err}"
    );
}

#[test]
fn bad_inputs_are_refused_with_one_line_naming_the_file() {
    let f = fixture("bad");
    let p = |s: &str| f.dir.join(s);
    assert_refused(
        &f,
        &["--source-mask", "missing.mask.png"],
        "missing.mask.png",
        "no such file",
    );
    image::GrayImage::new(640, 480)
        .save(p("empty.mask.png"))
        .unwrap();
    assert_refused(
        &f,
        &["--source-mask", "empty.mask.png"],
        "empty.mask.png",
        "empty",
    );
    image::GrayImage::new(320, 240)
        .save(p("small.mask.png"))
        .unwrap();
    assert_refused(
        &f,
        &["--target-mask", "small.mask.png"],
        "small.mask.png",
        "size",
    );
    std::fs::write(p("bad.toml"), "[gicp]\nneighbours = 1\n").unwrap();
    assert_refused(&f, &["--config", "bad.toml"], "bad.toml", "gicp.neighbours");
    std::fs::write(p("bad_share.toml"), "[planar]\nequal_match = 1.5\n").unwrap();
    assert_refused(
        &f,
        &["--config", "bad_share.toml"],
        "bad_share.toml",
        "planar.equal_match",
    );
    // A mask over a few pixels only.
    let mut tiny = image::GrayImage::new(640, 480);
    for u in 0..4 {
        tiny.put_pixel(320 + u, 240, image::Luma([255]));
    }
    tiny.save(p("tiny.mask.png")).unwrap();
    assert_refused(
        &f,
        &["--source-mask", "tiny.mask.png"],
        "tiny.mask.png",
        "too few valid points",
    );
    // Depth of another size than colour.
    std::fs::copy(p("kf.color.png"), p("odd.color.png")).unwrap();
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::new(320, 240)
        .save(p("odd.depth.png"))
        .unwrap();
    let d = |s: &str| f.dir.join(s).display().to_string();
    let out = Command::new(env!("CARGO_BIN_EXE_perception_sidecar"))
        .args([
            "align",
            "--camera",
            &d("camera.json"),
            "--source",
            &d("odd"),
            "--target",
            &d("live"),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        err.contains("odd.depth.png") && err.contains("differs"),
        "{err}"
    );
}

/// `align` with `camera.json` replaced by `json` (the frames stay as rendered).
fn align_with_camera(f: &Fixture, name: &str, json: &str) -> (i32, String, String) {
    let camera = f.dir.join(name);
    std::fs::write(&camera, json).unwrap();
    let d = |s: &str| f.dir.join(s).display().to_string();
    let out = Command::new(env!("CARGO_BIN_EXE_perception_sidecar"))
        .args(["align", "--camera", &d(name), "--source", &d("kf")])
        .args(["--target", &d("live"), "--json"])
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

#[test]
fn intrinsics_no_camera_has_are_refused_by_field_instead_of_panicking() {
    let f = fixture("intrinsics");
    // Each once crashed kiddo or indexing, or gave a 26 km ΔT with exit 0 (issue 15).
    for (i, (spoiled, field)) in [
        (r#""fx":1e-300,"fy":1e-300"#, "fx"),
        (r#""fx":1e300,"fy":1e300"#, "fx"),
        (r#""fx":615,"fy":615,"cx":-1e308"#, "cx"),
        (r#""fx":615,"fy":615,"cx":1e9"#, "cx"),
    ]
    .into_iter()
    .enumerate()
    {
        let mut fields = format!(r#"{{"width":640,"height":480,{spoiled},"depth_scale":0.001"#);
        for (key, value) in [("cx", "319.5"), ("cy", "239.5")] {
            if !spoiled.contains(key) {
                fields.push_str(&format!(r#","{key}":{value}"#));
            }
        }
        fields.push('}');
        let name = format!("camera{i}.json");
        let (code, out, err) = align_with_camera(&f, &name, &fields);
        assert_eq!(code, 2, "{fields}: stdout {out} stderr {err}");
        assert!(
            err.contains(&name) && err.contains(&format!("`{field}`")),
            "{fields}: {err}"
        );
        assert!(out.is_empty() && !err.contains("panicked"), "{err}");
    }
}

#[test]
fn a_mask_over_the_whole_image_gives_the_true_motion_or_a_named_refusal() {
    let f = fixture("full_mask");
    let full = image::GrayImage::from_pixel(640, 480, image::Luma([255]));
    full.save(f.dir.join("full.mask.png")).unwrap();
    let (code, out, err) = align(
        &f,
        &[
            "--source-mask",
            "full.mask.png",
            "--target-mask",
            "full.mask.png",
        ],
    );
    match code {
        0 => {
            let v: serde_json::Value = serde_json::from_str(&out).unwrap();
            let rows: [[f64; 4]; 4] = serde_json::from_value(v["delta_cam"].clone()).unwrap();
            let d = isometry_from_rows(&rows).unwrap();
            let (dt, dr) = (
                osil_shared::se3::translation_distance(&d, &f.truth),
                osil_shared::se3::rotation_distance(&d, &f.truth).to_degrees(),
            );
            assert!(
                dt < 0.01 && dr < 2.0,
                "an accepted ΔT is off by {dt} m / {dr}°: {v}"
            );
        }
        2 => assert!(err.contains("registration refused"), "{err}"),
        _ => panic!("exit {code}: {err}"),
    }
}

#[test]
fn a_nan_or_out_of_range_alignment_setting_is_refused_by_name() {
    let f = fixture("nan_config");
    for (file, text, field) in [
        (
            "nan_penalty.toml",
            "[ransac]\nrotation_penalty_per_rad = nan\n",
            "ransac.rotation_penalty_per_rad",
        ),
        (
            "nan_voxel.toml",
            "[keypoints]\nvoxel_m = nan\n",
            "keypoints.voxel_m",
        ),
        (
            "nan_eps.toml",
            "[gicp]\ntranslation_eps_m = nan\n",
            "gicp.translation_eps_m",
        ),
        (
            "huge_jump.toml",
            "[localize]\ncluster_jump_m = 1e300\n",
            "localize.cluster_jump_m",
        ),
        (
            "no_floor.toml",
            "[quality]\nmin_fitness = 2.0\n",
            "quality.min_fitness",
        ),
    ] {
        std::fs::write(f.dir.join(file), text).unwrap();
        assert_refused(&f, &["--config", file], file, field);
    }
}
