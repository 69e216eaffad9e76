//! A task's world as a MuJoCo scene (MJCF): MuJoCo Menagerie's Panda at the robot base, the
//! table, every object a body of its own — free to fall, tip, slide and be pushed, with its
//! mass, friction and collision geometry —, the button's cap on a sprung joint, the smudge's
//! cells drawn on the table, and the wrist camera with the D435's intrinsics.
//!
//! The scene's frame is the robot base `O` (the Panda's `link0` stands at its origin); the
//! osil-sim world's table frame lies at `T_O_world`. Names tie the scene to the world:
//! body `<name>` (joint `<name>/free`, geoms `<name>/<part>`) for each object,
//! `button/cap` and its joint `button/press`, geoms `smudge/cell/<k>`, `osil/table`, and the
//! mocap body `osil/camera` carrying the camera `osil/wrist`.

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use osil_shared::camera::CameraIntrinsics;
use osil_shared::file_error::FileError;
use osil_sim::camera::robot_base;
use osil_sim::world::{Body, BodyKind, Part, Surface, World};
use osil_sim::Shape;

use crate::physics::{is_object, volume, PhysicalParams};

/// The control cycle's physics step (s): one MuJoCo step per millisecond, in lock-step with
/// the controller's cycle.
pub const TIMESTEP_S: f64 = 0.001;
/// Iterations of MuJoCo's no-slip solver after each step: without it a held object creeps
/// down (or up, pressed on) the fingers under a steady load far inside the friction cone
/// (MuJoCo issue 239), a millimetre a few seconds.
const NOSLIP_ITERATIONS: u32 = 3;
/// How far below its rest the button's cap may be pushed (m): past its 6 mm travel, short of
/// the base it slides into.
pub const BUTTON_STROKE_M: f64 = 0.011;
/// The time constant of a contact of an object weighing [`REFERENCE_MASS_KG`] (s, MuJoCo's
/// default): MuJoCo's soft contact is as stiff as the bodies are heavy — at the default a 4 g
/// tea bag squeezed with 20 N lets the fingers sink 13 mm into its 36 mm —, so an object's
/// time constant scales with the square root of its mass (its surface as stiff as the
/// reference's), within [2 steps, the default].
const CONTACT_TIMECONST_S: f64 = 0.02;
/// See [`CONTACT_TIMECONST_S`] (kg).
const REFERENCE_MASS_KG: f64 = 0.1;

/// The time constant of the contacts of an object of `mass_kg` (see [`CONTACT_TIMECONST_S`]).
fn contact_timeconst_s(mass_kg: f64) -> f64 {
    (CONTACT_TIMECONST_S * (mass_kg / REFERENCE_MASS_KG).sqrt())
        .clamp(2.0 * TIMESTEP_S, CONTACT_TIMECONST_S)
}
/// Torsional friction of the objects' contacts (m): what keeps a held object from turning
/// about the fingers' axis (condim 4).
const TORSIONAL_FRICTION_M: f64 = 0.02;

/// A soft object's felt pad: its thickness, which is also how far it can be pressed in (m),
/// its mass (kg) and its spring's damping (N·s/m).
pub const PAD_THICKNESS_M: f64 = 0.006;
const PAD_MASS_KG: f64 = 0.003;
const PAD_DAMPING_N_S_M: f64 = 5.0;
/// The suffix of a soft object's pad body and joint (`eraser/pad`).
pub const PAD_SUFFIX: &str = "/pad";
/// The name of the world's light.
pub const SUN: &str = "osil/sun";
/// The name of the table's geom.
pub const TABLE_GEOM: &str = "osil/table";
/// The name of the wrist camera's mocap body.
pub const CAMERA_BODY: &str = "osil/camera";
/// The name of the wrist camera.
pub const CAMERA: &str = "osil/wrist";
/// The button's cap body.
pub const BUTTON_CAP: &str = "button/cap";
/// The button cap's sprung joint.
pub const BUTTON_JOINT: &str = "button/press";
/// The prefix of the smudge's cell geoms (`smudge/cell/<k>`).
pub const SMUDGE_CELL: &str = "smudge/cell/";

/// The osil-sim world's table frame in the scene's (robot base) frame, `T_O_world`.
pub fn world_in_base() -> Isometry3<f64> {
    robot_base().inverse()
}

/// The scene of `world` (resized and weighed by `params`) with the Panda of `panda_dir`, as
/// MJCF text.
pub fn mjcf(
    world: &World,
    params: &PhysicalParams,
    panda_dir: &Path,
    camera: &CameraIntrinsics,
) -> String {
    let dir = panda_dir.display();
    let mut xml = String::new();
    let _ = writeln!(xml, "<mujoco model=\"osil tabletop\">");
    let _ = writeln!(xml, "  <include file=\"{dir}/panda.xml\"/>");
    let _ = writeln!(xml, "  <compiler meshdir=\"{dir}/assets\"/>");
    let _ = writeln!(
        xml,
        "  <option timestep=\"{TIMESTEP_S}\" integrator=\"implicitfast\" cone=\"elliptic\" impratio=\"10\" noslip_iterations=\"{NOSLIP_ITERATIONS}\"/>"
    );
    let _ = writeln!(
        xml,
        "  <visual>\n    <global offwidth=\"{}\" offheight=\"{}\"/>\n    <quality shadowsize=\"0\"/>\n    <headlight active=\"0\"/>\n    <map znear=\"0.01\" zfar=\"40\"/>\n  </visual>",
        camera.width, camera.height
    );
    xml.push_str(&assets(world));
    xml.push_str("  <worldbody>\n");
    let light = -world.light.toward;
    let _ = writeln!(
        xml,
        "    <light name=\"{SUN}\" directional=\"true\" dir=\"{}\" diffuse=\"{d} {d} {d}\" ambient=\"{a} {a} {a}\" specular=\"0 0 0\" castshadow=\"false\"/>",
        v3(&light),
        d = 1.0 - world.light.ambient,
        a = world.light.ambient
    );
    let table_z = world_in_base().translation.z;
    let _ = writeln!(
        xml,
        "    <geom name=\"{TABLE_GEOM}\" type=\"plane\" pos=\"0 0 {table_z}\" size=\"2 2 0.01\" material=\"osil/table\"/>"
    );
    for body in &world.bodies {
        xml.push_str(&body_xml(body, params));
    }
    xml.push_str(&camera_xml(camera));
    xml.push_str("  </worldbody>\n");
    // The cap slides into its base (a static body's child still collides with it).
    if let Some(button) = world
        .bodies
        .iter()
        .find(|b| matches!(b.kind, BodyKind::Button { .. }))
    {
        let _ = writeln!(
            xml,
            "  <contact>\n    <exclude body1=\"{}\" body2=\"{BUTTON_CAP}\"/>\n  </contact>",
            button.name
        );
    }
    xml.push_str("</mujoco>\n");
    xml
}

/// Writes the scene to `path`.
pub fn write(path: &Path, xml: &str) -> Result<(), FileError> {
    std::fs::write(path, xml).map_err(|e| FileError::new(path, e))
}

fn v3(v: &Vector3<f64>) -> String {
    format!("{} {} {}", v.x, v.y, v.z)
}

fn quat(q: &UnitQuaternion<f64>) -> String {
    format!("{} {} {} {}", q.w, q.i, q.j, q.k)
}

fn rgba(c: [u8; 3]) -> String {
    let f = |x: u8| f64::from(x) / 255.0;
    format!("{} {} {} 1", f(c[0]), f(c[1]), f(c[2]))
}

/// The table's checker and one material per checkered part (MuJoCo's builtin checker: two
/// squares a side per repetition).
fn assets(world: &World) -> String {
    let mut xml = String::from("  <asset>\n");
    let mut checker = |name: &str, surface: &Surface| {
        if let Surface::Checker { a, b, size_m } = *surface {
            let f = |x: u8| f64::from(x) / 255.0;
            let _ = writeln!(
                xml,
                "    <texture name=\"{name}\" type=\"2d\" builtin=\"checker\" rgb1=\"{} {} {}\" rgb2=\"{} {} {}\" width=\"64\" height=\"64\"/>\n    <material name=\"{name}\" texture=\"{name}\" texuniform=\"true\" texrepeat=\"{r} {r}\" specular=\"0\" shininess=\"0\"/>",
                f(a[0]), f(a[1]), f(a[2]), f(b[0]), f(b[1]), f(b[2]),
                r = 1.0 / (2.0 * size_m)
            );
        }
    };
    checker("osil/table", &world.table);
    for body in &world.bodies {
        for (k, part) in body.parts.iter().enumerate() {
            checker(&format!("{}/{k}", body.name), &part.surface);
        }
    }
    xml.push_str("  </asset>\n");
    xml
}

/// A part's geom: its primitive, its pose in the body, its colour or checker material.
fn geom_xml(name: &str, part: &Part, extra: &str) -> String {
    let (kind, size) = match part.shape {
        Shape::Cuboid { half } => ("box", v3(&half)),
        Shape::Cylinder {
            radius,
            half_height,
        } => ("cylinder", format!("{radius} {half_height}")),
        Shape::Ellipsoid { radii } => ("ellipsoid", v3(&radii)),
        Shape::Capsule {
            radius,
            half_length,
        } => ("capsule", format!("{radius} {half_length}")),
    };
    let look = match part.surface {
        Surface::Solid(c) => format!("rgba=\"{}\"", rgba(c)),
        Surface::Checker { .. } => format!("material=\"{name}\""),
    };
    format!(
        "      <geom name=\"{name}\" type=\"{kind}\" size=\"{size}\" pos=\"{}\" quat=\"{}\" {look} {extra}/>\n",
        v3(&part.offset.translation.vector),
        quat(&part.offset.rotation)
    )
}

/// One body of the world in the scene: an object (free, weighed, with friction), the button
/// (a static base and a sprung cap) or the smudge (cells drawn on the table, no collision).
fn body_xml(body: &Body, params: &PhysicalParams) -> String {
    let pose = world_in_base() * body.pose;
    let (pos, rot) = (v3(&pose.translation.vector), quat(&pose.rotation));
    let name = &body.name;
    let mut xml = format!("    <body name=\"{name}\" pos=\"{pos}\" quat=\"{rot}\">\n");
    match body.kind {
        _ if is_object(body) => xml.push_str(&object_xml(body, params)),
        BodyKind::Button { .. } => {
            let cap = cap_part(body);
            for (k, part) in body.parts.iter().enumerate().filter(|(k, _)| *k != cap) {
                xml.push_str(&geom_xml(&format!("{name}/{k}"), part, ""));
            }
            let _ = writeln!(
                xml,
                "      <body name=\"{BUTTON_CAP}\">\n      <joint name=\"{BUTTON_JOINT}\" type=\"slide\" axis=\"0 0 1\" range=\"-{BUTTON_STROKE_M} 0\" stiffness=\"{}\" springref=\"0\" damping=\"2\"/>",
                params.button_stiffness_n_m
            );
            xml.push_str(&geom_xml(
                &format!("{name}/{cap}"),
                &body.parts[cap],
                "mass=\"0.01\"",
            ));
            xml.push_str("      </body>\n");
        }
        _ => {
            // The smudge: marks on the table, erased by what rubs them (see `wipe`).
            for (k, part) in body.parts.iter().enumerate() {
                let cell = format!("{SMUDGE_CELL}{k}");
                xml.push_str(&geom_xml(&cell, part, "contype=\"0\" conaffinity=\"0\""));
            }
        }
    }
    xml.push_str("    </body>\n");
    xml
}

/// An object's free joint and geoms: each part weighed by its share of the volume, with the
/// object's friction taking precedence in its contacts (a grasp holds by the object's
/// surface); a soft object's lowest part (a cuboid: the eraser) has its bottom slice as a felt
/// pad on a sprung slide joint, so that pressing it on gives a force of the spring's, not of
/// the arm's stiffness.
fn object_xml(body: &Body, params: &PhysicalParams) -> String {
    let name = &body.name;
    let physics = params.body(name);
    let total: f64 = body.parts.iter().map(|p| volume(&p.shape)).sum();
    let mass_kg = physics.map_or(0.05, |p| p.mass_kg);
    let mu = physics.map_or(crate::physics::NOMINAL_FRICTION, |p| p.friction);
    let contact = format!(
        "friction=\"{mu} {TORSIONAL_FRICTION_M} 0.0001\" condim=\"4\" priority=\"1\" solref=\"{} 1\"",
        contact_timeconst_s(mass_kg)
    );
    let mut xml = format!("      <freejoint name=\"{name}/free\"/>\n");
    let lowest = (0..body.parts.len()).min_by(|&a, &b| {
        let bottom = |p: &Part| {
            p.offset.translation.z
                - p.shape
                    .half_extent_along(&(p.offset.rotation.inverse() * Vector3::z()))
        };
        bottom(&body.parts[a]).total_cmp(&bottom(&body.parts[b]))
    });
    let pad = physics.and_then(|p| p.pad_stiffness_n_m).zip(lowest);
    for (k, part) in body.parts.iter().enumerate() {
        let mass = mass_kg * volume(&part.shape) / total;
        let (held, felt) = match (pad, part.shape) {
            (Some((stiffness, lowest)), Shape::Cuboid { half })
                if lowest == k && half.z > PAD_THICKNESS_M =>
            {
                split_pad(part, half, stiffness)
            }
            _ => (*part, None),
        };
        xml.push_str(&geom_xml(
            &format!("{name}/{k}"),
            &held,
            &format!("mass=\"{mass}\" {contact}"),
        ));
        if let Some((felt, stiffness)) = felt {
            let _ = writeln!(
                xml,
                "      <body name=\"{name}{PAD_SUFFIX}\">\n      <joint name=\"{name}{PAD_SUFFIX}\" type=\"slide\" axis=\"0 0 1\" range=\"0 {PAD_THICKNESS_M}\" stiffness=\"{stiffness}\" springref=\"0\" damping=\"{PAD_DAMPING_N_S_M}\"/>"
            );
            xml.push_str(&geom_xml(
                &format!("{name}{PAD_SUFFIX}"),
                &felt,
                &format!("mass=\"{PAD_MASS_KG}\" {contact}"),
            ));
            xml.push_str("      </body>\n");
        }
    }
    xml
}

/// A cuboid part cut into the part above its pad and the pad (its bottom
/// [`PAD_THICKNESS_M`]), with the pad's spring.
fn split_pad(part: &Part, half: Vector3<f64>, stiffness: f64) -> (Part, Option<(Part, f64)>) {
    let t = PAD_THICKNESS_M / 2.0;
    let shifted = |dz: f64, hz: f64| Part {
        shape: Shape::Cuboid {
            half: Vector3::new(half.x, half.y, hz),
        },
        offset: part.offset * Isometry3::translation(0.0, 0.0, dz),
        surface: part.surface,
    };
    (
        shifted(t, half.z - t),
        Some((shifted(t - half.z, t), stiffness)),
    )
}

/// The button's cap: its part with the highest top.
pub fn cap_part(body: &Body) -> usize {
    let top = |p: &Part| {
        p.offset.translation.z
            + p.shape
                .half_extent_along(&(p.offset.rotation.inverse() * Vector3::z()))
    };
    (0..body.parts.len())
        .max_by(|&a, &b| top(&body.parts[a]).total_cmp(&top(&body.parts[b])))
        .unwrap_or(0)
}

/// The wrist camera on its mocap body (placed each frame at the hand's `T_ee_cam`), with the
/// pinhole intrinsics of `camera` (MuJoCo looks along its −z with +y up).
fn camera_xml(camera: &CameraIntrinsics) -> String {
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    // The sensor size only scales focal length and principal point together; 1 µm pixels.
    let pixel = 1e-6;
    format!(
        "    <body name=\"{CAMERA_BODY}\" mocap=\"true\">\n      <camera name=\"{CAMERA}\" resolution=\"{} {}\" sensorsize=\"{} {}\" focalpixel=\"{} {}\" principalpixel=\"{} {}\"/>\n    </body>\n",
        camera.width,
        camera.height,
        w * pixel,
        h * pixel,
        camera.fx,
        camera.fy,
        camera.cx - (w - 1.0) / 2.0,
        (h - 1.0) / 2.0 - camera.cy,
    )
}
