//! GICP with RANSAC on synthetic clouds with known camera motions.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use osil_sim::shape::Shape;
use osil_sim::synthetic::{cup, look_at, small_cube, surface_view, Object, SurfaceSamples};
use perception_sidecar::cloud::Cloud;
use perception_sidecar::register::gicp::{GicpParams, PreparedCloud};
use perception_sidecar::register::robust::{align_robust, Prior, RobustParams};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

/// The keyframe camera looks at the object from 0.4 m, obliquely (three faces of a cube).
fn keyframe_camera() -> Isometry3<f64> {
    let look = UnitQuaternion::face_towards(&Vector3::new(-0.2, -0.25, -0.35), &Vector3::z());
    // Optical frame: z forward, y down.
    Isometry3::from_parts(
        Translation3::new(0.2, 0.25, 0.35),
        look * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI),
    )
}

/// 10° and 3 cm, as the peer comparison in REFERENCE.md.
fn camera_motion() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.02, -0.015, 0.015),
        UnitQuaternion::from_scaled_axis(
            Vector3::new(0.3, -0.5, 0.8).normalize() * 10f64.to_radians(),
        ),
    )
}

fn robust(live: &Cloud, keyframe: &Cloud) -> Isometry3<f64> {
    robust_knowing(live, keyframe, &Prior::default())
}

/// The estimated `ΔT_cam` of `live` onto `keyframe`, the caller knowing `prior`.
fn robust_knowing(live: &Cloud, keyframe: &Cloud, prior: &Prior) -> Isometry3<f64> {
    let gicp = GicpParams::default();
    let (l, k) = (
        PreparedCloud::new(&live.points, gicp.neighbours),
        PreparedCloud::new(&keyframe.points, gicp.neighbours),
    );
    align_robust(&l, &k, &gicp, &RobustParams::default(), prior)
        .live_to_keyframe
        .inverse()
}

/// Views of `object` from the keyframe camera and from the live camera `T_kf_live = Δ⁻¹`
/// (so that live points are `Δ · keyframe points`).
fn views(object: &Object, delta: &Isometry3<f64>, noise: f64) -> (Cloud, Cloud) {
    let kf = keyframe_camera();
    let live_cam = kf * delta.inverse();
    (
        cloud(surface_view(object, &kf, 2000, noise, 1)),
        cloud(surface_view(object, &live_cam, 2000, noise, 2)),
    )
}

/// The sampled surface as the alignment's cloud.
fn cloud(samples: SurfaceSamples) -> Cloud {
    Cloud {
        points: samples.points,
        colors: samples.colors,
    }
}

/// (centroid error m, rotation error deg) of `estimate` against `truth`, for an object whose
/// centre is `centre` in the keyframe camera frame.
fn errors(estimate: &Isometry3<f64>, truth: &Isometry3<f64>, centre: &Point3<f64>) -> (f64, f64) {
    (
        (estimate * centre - truth * centre).norm(),
        estimate.rotation.angle_to(&truth.rotation).to_degrees(),
    )
}

fn centre_in_keyframe(object: &Object) -> Point3<f64> {
    keyframe_camera().inverse() * Point3::from(object.pose.translation.vector)
}

/// The robust alignment of `live` onto `keyframe` recovers `delta` within `max_m` at the
/// object's centre and `max_deg`.
fn assert_recovered(
    object: &Object,
    live: &Cloud,
    keyframe: &Cloud,
    delta: &Isometry3<f64>,
    max_m: f64,
    max_deg: f64,
) {
    let (dc, dr) = errors(&robust(live, keyframe), delta, &centre_in_keyframe(object));
    assert!(
        dc <= max_m && dr <= max_deg,
        "{:.4} mm, {:.4}°",
        dc * 1e3,
        dr
    );
}

#[test]
fn noise_free_motion_is_recovered_to_a_tenth_of_a_millimetre() {
    let object = small_cube();
    let delta = camera_motion();
    let keyframe = cloud(surface_view(&object, &keyframe_camera(), 2000, 0.0, 1));
    let live = Cloud {
        points: keyframe.points.iter().map(|p| delta * p).collect(),
        colors: keyframe.colors.clone(),
    };
    assert_recovered(&object, &live, &keyframe, &delta, 1e-4, 0.01);
}

#[test]
fn a_noisy_cube_from_one_view_is_within_a_millimetre_and_a_degree() {
    let object = small_cube();
    let delta = camera_motion();
    let (keyframe, live) = views(&object, &delta, 0.001);
    assert_recovered(&object, &live, &keyframe, &delta, 1e-3, 1.0);
}

#[test]
fn a_noisy_cup_from_one_view_is_within_a_millimetre_and_a_degree_but_for_its_symmetry() {
    let object = cup();
    let delta = camera_motion();
    let (keyframe, live) = views(&object, &delta, 0.001);
    let estimate = robust(&live, &keyframe);
    let centre = centre_in_keyframe(&object);
    let (dc, _) = errors(&estimate, &delta, &centre);
    // Rotation about the cup's own axis is unobservable from geometry: compare the axis.
    let axis = keyframe_camera().inverse().rotation * Vector3::z();
    let tilt = (estimate.rotation * axis)
        .angle(&(delta.rotation * axis))
        .to_degrees();
    assert!(
        dc <= 1e-3 && tilt <= 1.0,
        "{:.3} mm, axis off by {:.3}°",
        dc * 1e3,
        tilt
    );
}

#[test]
fn thirty_percent_outliers_are_survived_with_ransac() {
    let object = small_cube();
    let delta = camera_motion();
    let (keyframe, mut live) = views(&object, &delta, 0.001);
    let mut rng = SmallRng::seed_from_u64(9);
    let centre = live.centroid();
    let outliers = live.len() * 3 / 7; // 30 % of the final cloud
    for _ in 0..outliers {
        let offset = Vector3::from_fn(|_, _| rng.random_range(-0.1..0.1));
        live.points.push(centre + offset);
        live.colors.push([0, 0, 0]);
    }
    assert_recovered(&object, &live, &keyframe, &delta, 1e-3, 1.0);
}

#[test]
fn aligning_there_and_back_composes_to_the_identity() {
    let object = small_cube();
    let (a, b) = views(&object, &camera_motion(), 0.001);
    let there = robust(&b, &a);
    let back = robust(&a, &b);
    let loop_ = there * back;
    // Measured at the object: the loop's rotation error has a 0.5 m lever arm to the camera.
    let centre = centre_in_keyframe(&object);
    let (dc, dr) = errors(&loop_, &Isometry3::identity(), &centre);
    assert!(dc < 1e-3 && dr < 0.5, "{:.3} mm, {:.3}°", dc * 1e3, dr);
}

#[test]
fn a_lying_screwdriver_is_registered_in_full_once_the_vertical_is_known() {
    // A capsule lying on the table along a turned horizontal axis: turned about that axis it
    // maps onto itself, so its points cannot say how the camera stands about it; the table
    // can (what rests on it moves in its plane), and the vertical in each camera frame says
    // where the table is.
    let object = Object {
        shape: Shape::Capsule {
            radius: 0.013,
            half_length: 0.05,
        },
        pose: Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 0.013),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.4)
                * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2),
        ),
        color: [230, 170, 20],
    };
    let key_cam = look_at(Vector3::new(0.05, -0.08, 0.3), Vector3::new(0.0, 0.0, 0.0));
    let live_cam = look_at(
        Vector3::new(-0.06, 0.05, 0.36),
        Vector3::new(0.02, 0.01, 0.0),
    );
    let keyframe = cloud(surface_view(&object, &key_cam, 2000, 0.0005, 1));
    let live = cloud(surface_view(&object, &live_cam, 2000, 0.0005, 2));
    let up = |cam: &Isometry3<f64>| cam.rotation.inverse() * Vector3::z();
    let prior = Prior {
        up: Some((up(&live_cam), up(&key_cam))),
        ..Prior::default()
    };
    let estimate = robust_knowing(&live, &keyframe, &prior);
    // A capsule is the same end for end: the keyframe camera turned half about the vertical
    // through it is as right.
    let half_turn = Translation3::from(object.pose.translation.vector)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI)
        * Translation3::from(-object.pose.translation.vector);
    let off = |t: &Isometry3<f64>| estimate.rotation.angle_to(&t.rotation);
    let truth = [
        live_cam.inverse() * key_cam,
        live_cam.inverse() * half_turn * key_cam,
    ]
    .into_iter()
    .min_by(|a, b| off(a).total_cmp(&off(b)))
    .expect("two candidates");
    let centre = key_cam.inverse() * Point3::from(object.pose.translation.vector);
    let (dc, dr) = errors(&estimate, &truth, &centre);
    // The camera itself, 0.3 m away: a turn about the capsule's axis would move it most.
    let camera_off = (estimate.translation.vector - truth.translation.vector).norm();
    assert!(
        dc <= 1e-3 && dr <= 1.0 && camera_off <= 5e-3,
        "{:.3} mm at the capsule, {:.3}°, camera {:.1} mm off",
        dc * 1e3,
        dr,
        camera_off * 1e3
    );
}

#[test]
fn of_a_boxs_two_fitting_turns_the_one_nearer_the_expected_is_taken() {
    // An eraser-like box is the same turned half about the vertical. Seen from above after
    // the wrist turned 120° (the camera about its optical axis), the box fits that turn and
    // its mirror, −60°, equally: with nothing known the smaller turn wins; expecting a turn
    // 25° off the true one (the target where the demonstration saw it, turned since), the
    // true one must.
    let centre = Vector3::new(0.0, 0.0, 0.015);
    let object = Object {
        shape: Shape::Cuboid {
            half: Vector3::new(0.03, 0.015, 0.015),
        },
        pose: Isometry3::from_parts(
            Translation3::from(centre),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3),
        ),
        color: [60, 90, 200],
    };
    let turn_about = |pivot: Vector3<f64>, deg: f64| {
        Translation3::from(pivot)
            * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), deg.to_radians())
            * Translation3::from(-pivot)
    };
    // Straight above the box, looking down (optical z down): both turns show the same faces.
    let eye = centre + Vector3::new(0.0, 0.0, 0.3);
    let key_cam = Isometry3::from_parts(
        Translation3::from(eye),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
    );
    let live_cam = turn_about(eye, 120.0) * key_cam;
    let keyframe = cloud(surface_view(&object, &key_cam, 2000, 0.0005, 1));
    let live = cloud(surface_view(&object, &live_cam, 2000, 0.0005, 2));
    let up = |cam: &Isometry3<f64>| cam.rotation.inverse() * Vector3::z();
    let knowing = |expected: Option<Isometry3<f64>>| Prior {
        live_to_keyframe: None,
        up: Some((up(&live_cam), up(&key_cam))),
        expected_turn: expected.map(|e| e.rotation),
    };
    // ΔT_cam (live → keyframe, inverted) for the true turn and for its mirror.
    let true_turn = live_cam.inverse() * key_cam;
    let mirror = live_cam.inverse() * turn_about(centre, 180.0) * key_cam;
    let nearer = |estimate: &Isometry3<f64>| {
        estimate.rotation.angle_to(&true_turn.rotation)
            < estimate.rotation.angle_to(&mirror.rotation)
    };
    let unknowing = robust_knowing(&live, &keyframe, &knowing(None));
    assert!(
        !nearer(&unknowing),
        "expecting nothing the smaller turn (the mirror) is the likelier"
    );
    let expected = key_cam.inverse() * turn_about(centre, -25.0) * live_cam;
    let estimate = robust_knowing(&live, &keyframe, &knowing(Some(expected)));
    // Seen from straight above the box shows its turn by its edges alone: the choice of turn
    // is what this asserts, not a degree's accuracy.
    let local = Point3::from(key_cam.inverse() * centre);
    let (dc, dr) = errors(&estimate, &true_turn, &local);
    assert!(
        dc <= 5e-3 && dr <= 3.0,
        "{:.3} mm, {:.3}° off the true turn (mirror {:.1}° off)",
        dc * 1e3,
        dr,
        estimate.rotation.angle_to(&mirror.rotation).to_degrees()
    );
}
