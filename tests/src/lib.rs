//! End-to-end tests that start both processes (`rt_controller` and `perception_sidecar`)
//! and talk to them over the iceoryx2 link; they arrive with the link.
