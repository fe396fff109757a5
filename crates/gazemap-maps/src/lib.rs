//! Gaze maps (the paper's Sec. VI-B and Fig. 6, and its future work): the predicted gaze
//! distribution of a frame as a probability map on a surface — a sphere around the head, the
//! windshield plane, the road plane — seen through any camera (intrinsics, Brown–Conrady
//! distortion, `driver_camera_from_camera`), drawn as a heat map with the 50% and 95% region
//! contours, on a photo or on a schematic cabin view, per frame or accumulated over a drive.
//! The method, with formulas, is in `docs/maps.md`.
//!
//! - [`density`]: the prediction (model angle space) as a density per steradian of the
//!   driver-camera frame C.
//! - [`surface`]: sphere, windshield and road surfaces; where a camera ray lands and the solid
//!   angle its pixel subtends at the head (the head/camera parallax).
//! - [`scene`]: the scene camera and its per-pixel ray table.
//! - [`map`]: per-frame pixel probabilities (tail cut-off, bounding box) and accumulation.
//! - [`contour`]: region boundaries as pixel polylines.
//! - [`render`]: colour map, blending, contours, target marker, legend; the schematic cabin
//!   view; PNG and YUV4MPEG2 encoding (to bytes).
//! - [`shares`]: share of the probability on each marker group and on the forward road.
//!
//! This crate does no I/O: the binary reads the inputs and writes the images.

pub mod contour;
pub mod density;
mod error;
pub mod figure;
pub mod map;
pub mod render;
pub mod scene;
pub mod shares;
pub mod surface;

pub use contour::Contour;
pub use density::DirectionDensity;
pub use error::MapError;
pub use map::{FrameMap, MapOptions, MapScene, MapSceneRef, accumulate};
pub use render::DEFAULT_Y4M_FPS;
pub use scene::{RayTable, SceneCamera};
pub use surface::{DEFAULT_ROAD_CAMERA_HEIGHT_M, DEFAULT_ROAD_DIRECTION_DEG, PlaneKind, Surface};
