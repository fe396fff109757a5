//! The integration tests of `gazemap-vision`, one binary: the upstream AprilTag regression data
//! (detection and pose against the C library's output), the corner and pixel conventions on a
//! synthetic image, rendered headband sequences, and frame input.

mod support;

mod bad_input;
mod conventions;
mod headband;
mod tracking;
mod upstream;
