//! Alignment to flat targets (a smudge, a coaster) on rendered RGB-D frames: the 3-D fit
//! pins their plane, the outline registration their position and turn within it — also
//! when the held tool hides part of either view, and without a spurious turn for a round
//! target.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use osil_shared::camera::CameraIntrinsics;
use osil_sim::synthetic::look_at;
use osil_sim::{Body, DepthModel, Renderer, Shape, Surface, World};
use perception_sidecar::align::pipeline::{
    align_live, AlignConfig, LiveTarget, PreparedKeyframe, Prior,
};

/// The patch's pose in the world: on the table at the origin.
fn on_table() -> Isometry3<f64> {
    Isometry3::translation(0.0, 0.0, 0.0005)
}

/// A table checkered like the sim's, with `patch` lying flat on it; with a `held` box fixed
/// 12 cm in front of the camera at `t_world_cam` (what the gripper holds) when asked.
fn world(patch: Shape, t_world_cam: &Isometry3<f64>, held: bool) -> World {
    let mut world = World::table(Surface::Checker {
        a: [150, 136, 113],
        b: [135, 122, 100],
        size_m: 0.05,
    });
    world.bodies.push(Body::single(
        "patch",
        patch,
        Surface::Solid([45, 45, 50]),
        on_table(),
    ));
    if held {
        world.bodies.push(Body::single(
            "held",
            Shape::Cuboid {
                half: Vector3::new(0.02, 0.025, 0.01),
            },
            Surface::Solid([60, 80, 200]),
            t_world_cam * Isometry3::translation(-0.035, 0.0, 0.12),
        ));
    }
    world
}

/// A camera 0.35 m above the point (x, y), looking straight down, turned `yaw` about the
/// vertical.
fn camera_above(x: f64, y: f64, yaw: f64) -> Isometry3<f64> {
    let down = look_at(Vector3::new(0.0, 0.0, 0.35), Vector3::new(0.0, 0.001, 0.0));
    Translation3::new(x, y, 0.0) * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * down
}

/// Where the estimate puts the patch against the truth: the error of its centre (mm) and
/// of the camera's rotation (degrees), and the estimate's own rotation (degrees); the
/// registration knows `prior`.
fn estimate(
    patch: Shape,
    keyframe: &Isometry3<f64>,
    live: &Isometry3<f64>,
    held: bool,
    config: &AlignConfig,
    prior: &Prior,
) -> (f64, f64, f64) {
    let camera = CameraIntrinsics::d435_640x480();
    let renderer = Renderer::new(&camera);
    let sensor = DepthModel::default();
    let kf = renderer.render(&world(patch, keyframe, held), keyframe, &sensor, 1);
    let lv = renderer.render(&world(patch, live, held), live, &sensor, 2);
    let what = std::path::Path::new("flat");
    let prepared = PreparedKeyframe::new(&kf.frame, &camera, &kf.mask(0), config, what).unwrap();
    let mask = lv.mask(0);
    let found = align_live(
        &prepared,
        &lv.frame,
        &camera,
        LiveTarget::Mask(&mask),
        prior,
        config,
        what,
    )
    .unwrap();
    // T_O_cam(keyframe) = T_O_cam(live)·ΔT_cam.
    let truth = live.inverse() * keyframe;
    let centre = keyframe.inverse() * Point3::from(on_table().translation.vector);
    let centre_mm = (found.delta_cam * centre - truth * centre).norm() * 1e3;
    let turn_deg = found
        .delta_cam
        .rotation
        .angle_to(&truth.rotation)
        .to_degrees();
    (
        centre_mm,
        turn_deg,
        found.delta_cam.rotation.angle().to_degrees(),
    )
}

/// The estimate with the in-plane refinement, printed beside the one without it
/// (`-- --nocapture`).
fn with_and_without(
    what: &str,
    patch: Shape,
    keyframe: &Isometry3<f64>,
    live: &Isometry3<f64>,
    held: bool,
) -> (f64, f64, f64) {
    let nothing = Prior::default();
    let with = estimate(
        patch,
        keyframe,
        live,
        held,
        &AlignConfig::default(),
        &nothing,
    );
    let mut plain = AlignConfig::default();
    plain.planar.enabled = false;
    let without = estimate(patch, keyframe, live, held, &plain, &nothing);
    eprintln!(
        "{what}: centre {:.2} mm, turn {:.2}° with the outline registration; {:.2} mm, {:.2}° without",
        with.0, with.1, without.0, without.1
    );
    with
}

fn square() -> Shape {
    Shape::Cuboid {
        half: Vector3::new(0.06, 0.06, 0.0005),
    }
}

#[test]
fn a_flat_square_is_registered_in_its_plane() {
    let keyframe = camera_above(0.0, 0.0, 0.0);
    let live = camera_above(0.025, -0.015, 0.35);
    let (centre_mm, turn_deg, _) =
        with_and_without("square, 3 cm / 20°", square(), &keyframe, &live, false);
    assert!(
        centre_mm <= 1.5 && turn_deg <= 0.5,
        "patch centre off by {centre_mm:.2} mm, turn by {turn_deg:.2}°"
    );
}

#[test]
fn a_flat_square_half_hidden_by_the_held_tool_is_registered_the_short_way_round() {
    // The live camera turned 40°: a square also fits at −50° (and ±130°); the held tool hides
    // a different part of it in each view.
    let keyframe = camera_above(0.0, 0.0, 0.0);
    let live = camera_above(0.02, 0.01, 40f64.to_radians());
    let (centre_mm, turn_deg, _) =
        with_and_without("square half hidden, 40°", square(), &keyframe, &live, true);
    assert!(
        centre_mm <= 2.0 && turn_deg <= 1.0,
        "patch centre off by {centre_mm:.2} mm, turn by {turn_deg:.2}°"
    );
}

/// A 10 cm coaster.
fn coaster() -> Shape {
    Shape::Cylinder {
        radius: 0.05,
        half_height: 0.0005,
    }
}

/// The keyframe camera above the coaster, and the live one shifted 3.6 cm from it.
fn shifted_coaster_views() -> (Isometry3<f64>, Isometry3<f64>) {
    (camera_above(0.0, 0.0, 0.0), camera_above(0.03, 0.02, 0.0))
}

#[test]
fn a_round_target_gets_no_turn_it_cannot_show() {
    // A coaster seen after a pure shift: any turn about its centre fits its outline; the
    // estimate must not turn the camera for nothing.
    let (keyframe, live) = shifted_coaster_views();
    let (centre_mm, _, rotation_deg) =
        with_and_without("coaster, 3.6 cm shift", coaster(), &keyframe, &live, false);
    assert!(
        centre_mm <= 1.5 && rotation_deg <= 0.5,
        "coaster centre off by {centre_mm:.2} mm, estimate turns {rotation_deg:.2}°"
    );
}

#[test]
fn a_flat_square_takes_the_turn_nearest_the_expected_one() {
    // The live camera turned 60°: the square also fits at −30°, the smaller turn, which is
    // taken when nothing else is known. Expecting a turn 10° off the true one (the target
    // where the demonstration saw it, turned since) must bring the true one.
    let keyframe = camera_above(0.0, 0.0, 0.0);
    let live = camera_above(0.01, -0.01, 60f64.to_radians());
    let config = AlignConfig::default();
    let (_, unknowing_deg, _) = estimate(
        square(),
        &keyframe,
        &live,
        false,
        &config,
        &Prior::default(),
    );
    assert!(
        unknowing_deg > 45.0,
        "without a guess the smaller turn is taken ({unknowing_deg:.1}° off the true one)"
    );
    let turned_back = camera_above(0.01, -0.01, 50f64.to_radians());
    let prior = Prior {
        expected_turn: Some((keyframe.inverse() * turned_back).rotation),
        ..Prior::default()
    };
    let (centre_mm, turn_deg, _) = estimate(square(), &keyframe, &live, false, &config, &prior);
    assert!(
        centre_mm <= 1.5 && turn_deg <= 0.5,
        "patch centre off by {centre_mm:.2} mm, turn by {turn_deg:.2}°"
    );
}

#[test]
fn a_round_target_takes_the_expected_turn() {
    // Any turn about a coaster's centre fits its outline: of them, the one nearest the
    // expected turn (here the camera turned 30°, where the demonstration's view would put it).
    let (keyframe, live) = shifted_coaster_views();
    let guessed = camera_above(0.03, 0.02, 30f64.to_radians());
    let prior = Prior {
        expected_turn: Some((keyframe.inverse() * guessed).rotation),
        ..Prior::default()
    };
    let config = AlignConfig::default();
    let (centre_mm, _, rotation_deg) =
        estimate(coaster(), &keyframe, &live, false, &config, &prior);
    assert!(
        centre_mm <= 1.5 && (rotation_deg - 30.0).abs() <= 1.0,
        "coaster centre off by {centre_mm:.2} mm, estimate turns {rotation_deg:.2}° (expected 30°)"
    );
}
