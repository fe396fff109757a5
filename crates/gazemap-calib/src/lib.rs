//! Calibration of gaze targets and headbands from photos of AprilTags (the paper's Section V-A):
//! every tag's pose in one output frame — the driver camera's, or a headband's central tag's —
//! from photos that each show a few tags.
//!
//! 1. **Tag poses per photo** (`gazemap-vision`'s estimator on the undistorted corners), both
//!    solutions of the planar ambiguity kept.
//! 2. **View graph**: photos linked by the tags they share; the part connected to the reference
//!    is solved. A required tag (a marker) never seen, or seen only in photos not connected to the
//!    reference, is an error that names it, the photos, and a tag that would connect them.
//! 3. **Initial solution**: weighted Kabsch on the tags' 3-D corners, chained from the reference
//!    view along the maximum spanning tree of the graph; each tag's ambiguity is decided by the
//!    views that agree, then by the reprojection cost over all views that see it
//!    (`docs/calibration.md`).
//! 4. **Global refinement** (bundle adjustment): Levenberg–Marquardt on every corner's
//!    reprojection error through its camera's model with distortion, Huber loss, normal
//!    equations reduced by a Schur complement on the photo poses (dense on the tags: 6 × 27 =
//!    162 unknowns for a car), analytic Jacobians. Detections whose error stays far above the
//!    rest are rejected one at a time, worst first, and the refinement runs again.
//! 5. **Uncertainty**: the marginal covariance of each tag centre, `σ̂² [S⁻¹]` of the reduced
//!    system (which is the tags' marginal information with the photo poses eliminated), with
//!    `σ̂²` the residual variance; `sigma_m = √(tr Σ / 3)`, the isotropic RMS.
//!
//! Frames (`docs/calibration.md`): the output frame `W` is the reference's; a photo's pose is
//! `camera_from_world`, a tag's `world_from_tag` (its translation is the tag's centre, which is
//! the marker's position).
//!
//! # Why a hand-written solver
//!
//! The problem is small (≈ 20–50 photo poses, ≈ 30 tags, a few thousand residuals) and
//! structured. We looked at the crates: `levenberg-marquardt` (nalgebra, dense QR of the full
//! Jacobian, no robust loss, no structure, no covariance), `argmin` (general optimizers, no
//! least-squares structure), `tiny-solver` and `factrs` (factor-graph solvers with sparse
//! back ends and robust losses, but young APIs with their own Lie-group types, autodiff
//! Jacobians, and their own linear-algebra stacks; neither gives the marginal covariance of a
//! variable). The Schur complement with dense 6×6 blocks on nalgebra is ~300 lines, exploits the
//! structure exactly, gives the covariance from the same reduced matrix, and keeps the
//! dependency tree as it is. Its Jacobians are checked against central differences.
//!
//! # Overview
//!
//! - [`Problem`] ([`View`]s with their [`TagCorners`], [`Reference`], tag sizes,
//!   [`RequiredTag`]s, [`CalibParams`]) → [`calibrate`] → [`Calibration`] ([`SolvedTag`]s,
//!   [`SolvedView`]s, [`RejectedDetection`]s, RMS before/after, σ̂).
//! - [`scene`]: synthetic scenes of tags (the cabin of the simulator's car with helpers, a
//!   headband), camera placement, and ideal detections, for tests, examples and benchmarks.
//!
//! This crate does no I/O: the binary reads photos (through `gazemap-vision`) and files
//! (through `gazemap-formats`).

mod error;
mod init;
mod refine;
pub mod scene;
mod solve;

pub use error::CalibError;
pub use solve::{
    CalibParams, Calibration, Problem, Reference, RejectedDetection, RequiredTag, SolvedTag,
    SolvedView, TagCorners, View, ViewStatus, calibrate,
};
