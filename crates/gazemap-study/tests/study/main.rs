//! Integration tests of `gazemap-study`: the simulator against physical references and
//! configured statistics, the normalization against its formulas, and the gaze model and its
//! leave-one-driver-out evaluation, stream prediction, and the conformal calibration and Table I's groups from the markers
//! file. One test binary; each
//! module covers one concern.

mod calibration;
mod coregional;
mod evaluation;
mod normalization;
mod pose_norm;
mod simulator;
mod stream;
mod support;
mod video;
