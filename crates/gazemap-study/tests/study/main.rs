//! Integration tests of `gazemap-study`: the simulator against physical references and
//! configured statistics, the normalization against its formulas, and the gaze model and its
//! leave-one-driver-out evaluation, and stream prediction. One test binary; each
//! module covers one concern.

mod evaluation;
mod normalization;
mod pose_norm;
mod simulator;
mod stream;
mod support;
mod video;
