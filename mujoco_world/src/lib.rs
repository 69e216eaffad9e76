//! The MuJoCo world: osil's tasks in a physics engine no one here wrote, where the world
//! pushes back — a grasp is finger contact and friction, a released block falls and may tip,
//! the cup's walls stop the fingers, the button is a sprung joint, the eraser wipes only where
//! it rubs the table, and the arm feels every contact.
//!
//! - [`scene`]: a task's world (osil-sim's bodies) and its drawn [`physics`] as MJCF, beside
//!   MuJoCo Menagerie's Panda (`models/franka_emika_panda`, found by [`library`]), loaded and
//!   indexed by [`model`].
//! - [`plant`]: on the controller's side, the Panda's joints and Hand stepped in lock-step
//!   with the controller's cycle, under the simulated Panda's joint controller
//!   (`osil_fake_robot::plant::Plant`) — for the mock arm and for the fake Franka alike; its
//!   [`contact`]s raise the robot's collision reflexes, and it rubs the [`wipe`] smudge away.
//! - [`snapshot`]: the world's state after every cycle, published over the link
//!   (`sim/world`).
//! - [`camera`]: on the sidecar's side, the wrist camera ([`render`]ed by MuJoCo from the
//!   newest snapshot), with the world's [`facts`] for judging the trial.
//!
//! The library comes from the PyPI wheel `mujoco==3.17.0` (`scripts/install_mujoco.sh`); the
//! product crates take this crate through their `mujoco` feature.

pub mod camera;
pub mod contact;
pub mod error;
pub mod facts;
pub mod library;
pub mod model;
pub mod physics;
pub mod plant;
pub mod render;
pub mod scene;
pub mod snapshot;
pub mod wipe;

pub use camera::MujocoCamera;
pub use error::MujocoError;
pub use physics::PhysicalParams;
pub use plant::MujocoPlant;
