//! A recording played by librealsense at its reader's pace. realsense-rust starts a playback
//! in real time, frames sent as far apart as they were recorded, and librealsense's pipeline
//! keeps only the newest: a reader slower than the recording (a busy machine, a debug build)
//! loses frames, and a reader that starts late gets only the last. librealsense's own answer
//! is a playback device set to non-real time before it streams, which then sends the next
//! frame only once the reader has taken the last; realsense-rust does not reach that device,
//! so this opens the playback through librealsense's C API (realsense-sys, the same library
//! realsense-rust binds) and hands each frameset back as realsense-rust's.

use std::ffi::{CStr, CString};
use std::os::unix::ffi::OsStrExt;
use std::path::Path;
use std::ptr::{null_mut, NonNull};
use std::time::Duration;

use realsense_rust::frame::CompositeFrame;
use realsense_sys as sys;

/// The C call's error, as its message (the error freed).
fn check(err: *mut sys::rs2_error) -> Result<(), String> {
    if err.is_null() {
        return Ok(());
    }
    // SAFETY: `err` is an error librealsense returned; its message lives until it is freed.
    let message = unsafe {
        let message = CStr::from_ptr(sys::rs2_get_error_message(err))
            .to_string_lossy()
            .into_owned();
        sys::rs2_free_error(err);
        message
    };
    Err(message)
}

/// Calls `f` with an error slot; its result, or the error librealsense put there.
fn call<T>(f: impl FnOnce(*mut *mut sys::rs2_error) -> T) -> Result<T, String> {
    let mut err = null_mut();
    let value = f(&mut err);
    check(err).map(|()| value)
}

/// A non-real-time playback of one recording, streaming until dropped.
pub(super) struct Playback {
    context: *mut sys::rs2_context,
    config: *mut sys::rs2_config,
    pipeline: *mut sys::rs2_pipeline,
    /// The profile `start` returned; null until the pipeline streams.
    started: *mut sys::rs2_pipeline_profile,
}

// SAFETY: librealsense's context, config and pipeline may be used from any thread; the
// source owning this is used from one at a time.
unsafe impl Send for Playback {}

impl Playback {
    /// Opens the recording at `path` (every stream it holds, played once) and starts it, set
    /// to non-real time before its first frame. librealsense's refusal is the error.
    pub(super) fn open(path: &Path) -> Result<Self, String> {
        let file = CString::new(path.as_os_str().as_bytes())
            .map_err(|_| "the path holds a NUL byte".to_string())?;
        let mut playback = Self {
            context: null_mut(),
            config: null_mut(),
            pipeline: null_mut(),
            started: null_mut(),
        };
        // SAFETY: each pointer passed is one librealsense returned above it and still owned
        // by `playback` (freed by its drop, also on an early return).
        unsafe {
            playback.context = call(|e| sys::rs2_create_context(sys::RS2_API_VERSION as i32, e))?;
            playback.config = call(|e| sys::rs2_create_config(e))?;
            call(|e| {
                sys::rs2_config_enable_device_from_file_repeat_option(
                    playback.config,
                    file.as_ptr(),
                    0,
                    e,
                )
            })?;
            playback.pipeline = call(|e| sys::rs2_create_pipeline(playback.context, e))?;
            // The pipeline starts on the profile the config resolved (and cached): the
            // playback device is set before it streams.
            let resolved =
                call(|e| sys::rs2_config_resolve(playback.config, playback.pipeline, e))?;
            let device = call(|e| sys::rs2_pipeline_profile_get_device(resolved, e));
            sys::rs2_delete_pipeline_profile(resolved);
            let device = device?;
            let paced = call(|e| sys::rs2_playback_device_set_real_time(device, 0, e));
            sys::rs2_delete_device(device);
            paced?;
            playback.started = call(|e| {
                sys::rs2_pipeline_start_with_config(playback.pipeline, playback.config, e)
            })?;
        }
        Ok(playback)
    }

    /// The next frameset, or `None` when none came within `timeout` (the recording's end).
    pub(super) fn wait(&mut self, timeout: Duration) -> Result<Option<CompositeFrame>, String> {
        let mut frame = null_mut();
        let timeout_ms = timeout.as_millis().min(u128::from(u32::MAX)) as u32;
        // SAFETY: the pipeline is started (`open`); a frame it gives is owned by the caller,
        // which realsense-rust's `CompositeFrame` releases.
        let got = call(|e| unsafe {
            sys::rs2_pipeline_try_wait_for_frames(self.pipeline, &mut frame, timeout_ms, e)
        })?;
        Ok((got != 0)
            .then(|| NonNull::new(frame))
            .flatten()
            .map(CompositeFrame::from))
    }
}

impl Drop for Playback {
    fn drop(&mut self) {
        // SAFETY: each non-null pointer is owned here and freed once, the pipeline stopped
        // before what it uses.
        unsafe {
            if !self.started.is_null() {
                let _stopped = call(|e| sys::rs2_pipeline_stop(self.pipeline, e));
                sys::rs2_delete_pipeline_profile(self.started);
            }
            if !self.pipeline.is_null() {
                sys::rs2_delete_pipeline(self.pipeline);
            }
            if !self.config.is_null() {
                sys::rs2_delete_config(self.config);
            }
            if !self.context.is_null() {
                sys::rs2_delete_context(self.context);
            }
        }
    }
}
