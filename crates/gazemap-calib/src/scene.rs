//! Synthetic calibration scenes, for the tests, the example data and the benchmark: tags placed
//! anywhere (a car's cabin with its marker tags and helper tags, or a headband), portable-camera
//! viewpoints chosen the way a careful photographer would (each new photo overlapping what is
//! already connected to the reference), and the ideal corners of the tags a camera sees, with
//! optional Gaussian noise. Rendering the same scene to images is `gazemap-vision`'s
//! [`TagScene`](gazemap_vision::TagScene).
//!
//! Frames: everything is in the scene's world frame `W` (the driver camera's for a cabin, the
//! head's for a headband); a tag's pose is `world_from_tag` (its `−z` is the printed face's
//! outward normal), a camera's `camera_from_world`.

use gazemap_geometry::PinholeCamera;
use nalgebra::{
    Isometry3, Matrix3, Point2, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};
use rand::Rng;
use rand_distr::{Distribution, Normal};

use crate::TagCorners;
use crate::refine::tag_corners;

/// A tag of a scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneTag {
    /// The tag id.
    pub tag_id: u32,
    /// Edge of the black border, metres.
    pub size_m: f64,
    /// Its pose in the scene's frame.
    pub world_from_tag: Isometry3<f64>,
}

/// The pose of a tag centred at `centre` whose printed face looks at `towards` (its `z` axis,
/// into the tag, points away from it), turned by `roll` radians about its normal.
pub fn tag_facing(
    centre: Point3<f64>,
    towards: Point3<f64>,
    up: Vector3<f64>,
    roll: f64,
) -> Isometry3<f64> {
    let z = (centre - towards).normalize();
    // y (down in the printed tag) as close to −up as the normal allows.
    let mut y = -(up - z * z.dot(&up));
    if y.norm() < 1e-9 {
        y = z.cross(&Vector3::x());
    }
    let y = y.normalize();
    let x = y.cross(&z);
    let base = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    let rotation = UnitQuaternion::from_rotation_matrix(&base)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll);
    Isometry3::from_parts(Translation3::from(centre.coords), rotation)
}

/// `camera_from_world` of a camera at `eye` looking at `target`, its image `y` axis (down) as
/// close to `−up` as possible.
pub fn look_at(eye: Point3<f64>, target: Point3<f64>, up: Vector3<f64>) -> Isometry3<f64> {
    let z = (target - eye).normalize();
    let mut x = (-up).cross(&z);
    if x.norm() < 1e-9 {
        x = Vector3::x().cross(&z);
    }
    let x = x.normalize();
    let y = z.cross(&x);
    // Columns of world_from_camera are the camera axes.
    let world_from_camera = Isometry3::from_parts(
        Translation3::from(eye.coords),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
            Matrix3::from_columns(&[x, y, z]),
        )),
    );
    world_from_camera.inverse()
}

/// What a camera is taken to see of a tag (detection conditions of the AprilTag detector).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Visibility {
    /// Largest angle between the tag's outward normal and its line of sight, degrees.
    pub max_incidence_deg: f64,
    /// Smallest side (square root of the area of the corner quadrilateral), pixels.
    pub min_side_px: f64,
    /// Margin inside the image edges for the printed square with its white border, pixels.
    pub margin_px: f64,
}

impl Default for Visibility {
    fn default() -> Self {
        Self {
            max_incidence_deg: 65.0,
            min_side_px: 24.0,
            margin_px: 4.0,
        }
    }
}

/// The corners (pixels, AprilTag order) of `tag` seen by `camera` at `camera_from_world`, when
/// it is visible by `visibility`'s rules.
pub fn visible_corners(
    camera: &PinholeCamera,
    camera_from_world: &Isometry3<f64>,
    tag: &SceneTag,
    visibility: &Visibility,
) -> Option<[[f64; 2]; 4]> {
    let camera_from_tag = camera_from_world * tag.world_from_tag;
    let centre = camera_from_tag.translation.vector;
    let normal_out = -(camera_from_tag.rotation * Vector3::z());
    let to_camera = -centre.normalize();
    let cos = normal_out.dot(&to_camera);
    if cos < visibility.max_incidence_deg.to_radians().cos() {
        return None;
    }
    // The white border: 10/8 of the black square.
    let outer = tag_corners(tag.size_m * 10.0 / 8.0);
    let size = camera.image_size();
    let (w, h) = (f64::from(size.width), f64::from(size.height));
    for p in &outer {
        let q = camera.project(&(camera_from_tag * p))?;
        let m = visibility.margin_px;
        if !(q.x >= m && q.y >= m && q.x <= w - m && q.y <= h - m) {
            return None;
        }
    }
    let mut corners = [[0.0; 2]; 4];
    for (out, p) in corners.iter_mut().zip(tag_corners(tag.size_m)) {
        let q = camera.project(&(camera_from_tag * p))?;
        *out = [q.x, q.y];
    }
    let mut twice = 0.0;
    for k in 0..4 {
        let (a, b) = (corners[k], corners[(k + 1) % 4]);
        twice += a[0] * b[1] - b[0] * a[1];
    }
    ((0.5_f64 * f64::abs(twice)).sqrt() >= visibility.min_side_px).then_some(corners)
}

/// The ideal detections of every visible tag, with Gaussian corner noise `sigma_px` per
/// coordinate (0: exact).
pub fn detections<R: Rng>(
    camera: &PinholeCamera,
    camera_from_world: &Isometry3<f64>,
    tags: &[SceneTag],
    visibility: &Visibility,
    sigma_px: f64,
    rng: &mut R,
) -> Vec<TagCorners> {
    let noise = Normal::new(0.0, sigma_px.max(0.0)).expect("σ ≥ 0");
    tags.iter()
        .filter_map(|t| {
            visible_corners(camera, camera_from_world, t, visibility).map(|c| TagCorners {
                tag_id: t.tag_id,
                corners_px: c.map(|[u, v]| {
                    if sigma_px > 0.0 {
                        [u + noise.sample(rng), v + noise.sample(rng)]
                    } else {
                        [u, v]
                    }
                }),
            })
        })
        .collect()
}

/// A car's cabin: the marker tags at the markers' positions, facing the driver's head, and
/// helper tags around the head that the driver camera sees.
#[derive(Debug, Clone)]
pub struct Cabin {
    /// Every tag (markers first, then helpers).
    pub tags: Vec<SceneTag>,
    /// `(marker id, tag id)` of each marker.
    pub marker_tags: Vec<(u32, u32)>,
    /// The helper tags' ids.
    pub helper_tags: Vec<u32>,
    /// The nominal head position.
    pub head: Point3<f64>,
    /// The car's up direction.
    pub up: Vector3<f64>,
    /// The car's forward direction.
    pub forward: Vector3<f64>,
}

/// Marker tags get ids `100 + marker id`; helpers `200…`.
pub const MARKER_TAG_BASE: u32 = 100;
/// The first helper tag id.
pub const HELPER_TAG_BASE: u32 = 200;

/// Helper positions in the driver-camera frame, as (x/z, y/z, z): spread over the driver
/// camera's image (normalized coordinates within ±0.45 × ±0.25 of the optical axis) at 0.6–0.8
/// m, around the driver's head and seat.
const HELPERS: [[f64; 3]; 6] = [
    [-0.42, -0.22, 0.72],
    [0.42, -0.20, 0.76],
    [-0.40, 0.20, 0.66],
    [0.40, 0.21, 0.70],
    [0.02, -0.26, 0.80],
    [-0.08, 0.24, 0.62],
];

/// The cabin of a car whose markers are at `markers` (`(id, position)` in the driver-camera
/// frame), with the driver's head at `head` and the car's `up` and `forward` directions given in
/// that frame; `driver_camera` is the driver camera's position (the origin), helpers are placed
/// relative to it along the driver camera's axes. Marker tags have edge `marker_size_m`, the six helpers `helper_size_m`; each marker
/// tag faces the head, each helper faces halfway between the driver camera and the front of the
/// cabin, so that both the driver camera and photos from the front seats see it. `rng` turns
/// each tag about its normal.
#[allow(clippy::too_many_arguments)]
pub fn cabin<R: Rng>(
    markers: &[(u32, Point3<f64>)],
    head: Point3<f64>,
    up: Vector3<f64>,
    forward: Vector3<f64>,
    driver_camera: Point3<f64>,
    marker_size_m: f64,
    helper_size_m: f64,
    rng: &mut R,
) -> Cabin {
    let up = up.normalize();
    let forward = (forward - up * up.dot(&forward)).normalize();
    let mut tags = Vec::new();
    let mut marker_tags = Vec::new();
    for &(id, p) in markers {
        let tag_id = MARKER_TAG_BASE + id;
        let roll = rng.random_range(-0.3..0.3);
        tags.push(SceneTag {
            tag_id,
            size_m: marker_size_m,
            world_from_tag: tag_facing(p, head, up, roll),
        });
        marker_tags.push((id, tag_id));
    }
    let front = head + forward * 0.45;
    let towards = Point3::from((driver_camera.coords + front.coords) * 0.5);
    let mut helper_tags = Vec::new();
    for (k, [x, y, z]) in HELPERS.iter().enumerate() {
        let tag_id = HELPER_TAG_BASE + k as u32;
        let centre = driver_camera + Vector3::new(x * z, y * z, *z);
        let roll = rng.random_range(-0.3..0.3);
        tags.push(SceneTag {
            tag_id,
            size_m: helper_size_m,
            world_from_tag: tag_facing(centre, towards, up, roll),
        });
        helper_tags.push(tag_id);
    }
    Cabin {
        tags,
        marker_tags,
        helper_tags,
        head,
        up,
        forward,
    }
}

/// Where a photographer may stand and how many photos to take (see [`plan_photos`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhotoPlan {
    /// Centre of the region the eye may be in.
    pub centre: Point3<f64>,
    /// Its axes (unit vectors; the third is "up" for the camera's roll).
    pub axes: [Vector3<f64>; 3],
    /// Half-extents of the region along the axes, metres.
    pub half_extents: [f64; 3],
    /// Eyes nearer than this to `centre` are not used (a head in the way), metres.
    pub min_distance_m: f64,
    /// Photos to take.
    pub count: usize,
    /// Random viewpoints to choose from.
    pub candidates: usize,
}

/// Viewpoints for `plan.count` photos of `tags` by `camera`, chosen the way a careful
/// photographer would: among `plan.candidates` random viewpoints (eye in the plan's region,
/// aimed near a random tag, rolled up to ±14°), repeatedly the one that brings the most tags not
/// yet connected while sharing at least two tags with what is (starting from `connected`, the
/// tags the reference sees), then the one that sees the tags photographed least so far. Returns the `camera_from_world`
/// of each photo (fewer if no candidate connects).
pub fn plan_photos<R: Rng>(
    camera: &PinholeCamera,
    tags: &[SceneTag],
    connected: &[u32],
    plan: &PhotoPlan,
    visibility: &Visibility,
    rng: &mut R,
) -> Vec<Isometry3<f64>> {
    let (centre, axes, eye_box, count, candidates) = (
        plan.centre,
        plan.axes,
        plan.half_extents,
        plan.count,
        plan.candidates,
    );
    let up = axes[2];
    let mut pool: Vec<(Isometry3<f64>, Vec<u32>)> = Vec::new();
    for _ in 0..candidates {
        let eye = centre
            + axes[0] * rng.random_range(-eye_box[0]..eye_box[0])
            + axes[1] * rng.random_range(-eye_box[1]..eye_box[1])
            + axes[2] * rng.random_range(-eye_box[2]..eye_box[2]);
        if (eye - centre).norm() < plan.min_distance_m {
            continue;
        }
        let aim = &tags[rng.random_range(0..tags.len())];
        let jitter = Vector3::new(
            rng.random_range(-0.1..0.1),
            rng.random_range(-0.1..0.1),
            rng.random_range(-0.1..0.1),
        );
        let target = Point3::from(aim.world_from_tag.translation.vector + jitter);
        if (target - eye).norm() < 0.15 {
            continue;
        }
        let roll = UnitQuaternion::from_axis_angle(
            &nalgebra::Unit::new_normalize(target - eye),
            rng.random_range(-0.25..0.25),
        );
        let pose = look_at(eye, target, roll * up);
        let seen: Vec<u32> = tags
            .iter()
            .filter(|t| visible_corners(camera, &pose, t, visibility).is_some())
            .map(|t| t.tag_id)
            .collect();
        if seen.len() >= 2 {
            pool.push((pose, seen));
        }
    }
    let mut have: std::collections::BTreeSet<u32> = connected.iter().copied().collect();
    let mut chosen = Vec::new();
    let mut used = vec![false; pool.len()];
    let mut times: std::collections::BTreeMap<u32, usize> = std::collections::BTreeMap::new();
    while chosen.len() < count {
        let mut best: Option<(usize, (usize, usize))> = None;
        for (i, (_, seen)) in pool.iter().enumerate() {
            if used[i] {
                continue;
            }
            let shared = seen.iter().filter(|t| have.contains(t)).count();
            if shared < 2.min(have.len()) {
                continue;
            }
            let new = seen.len() - shared;
            // Then the tags photographed least so far: Σ 1/(1 + times seen)², in thousandths.
            let rarity: f64 = seen
                .iter()
                .map(|t| 1.0 / (1.0 + times.get(t).copied().unwrap_or(0) as f64).powi(2))
                .sum();
            let score = (new, (rarity * 1000.0) as usize);
            if best.is_none_or(|(_, s)| score > s) {
                best = Some((i, score));
            }
        }
        let Some((i, _)) = best else { break };
        used[i] = true;
        for t in &pool[i].1 {
            *times.entry(*t).or_insert(0usize) += 1;
        }
        have.extend(pool[i].1.iter().copied());
        chosen.push(pool[i].0);
    }
    chosen
}

/// The pixel of a world point, for tests.
pub fn project(
    camera: &PinholeCamera,
    camera_from_world: &Isometry3<f64>,
    p: &Point3<f64>,
) -> Option<Point2<f64>> {
    camera.project(&(camera_from_world * p))
}
