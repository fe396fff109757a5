//! A renderer of scenes of AprilTags placed anywhere ([`TagScene`]: a car's cabin with its marker
//! and helper tags, a headband), seen from any camera at any pose, for tests, benchmarks, the
//! calibration example data and the vision demo; [`HeadbandRenderer`] is the headband at a known
//! head pose seen by the driver camera. Each tag is a textured plane (its tag36h11 module image
//! within its white border) placed at `camera_from_world ∘ world_from_tag`, seen through the
//! camera's pinhole model with its lens distortion.
//!
//! Per frame: back-face culling (a tag whose printed face points away from the camera is not
//! drawn), the facing tags drawn far to near so that nearer tags occlude farther ones, Lambertian shading by a light at
//! the camera (an infrared illuminator beside the lens), `supersampling²` samples a pixel, an
//! illumination gradient across the image, Gaussian blur (optics and motion), and Gaussian
//! sensor noise, quantized to 8 bits. All randomness (gradient direction, noise) comes from the
//! seed, so a frame is reproducible bit for bit.

use gazemap_geometry::{DriverCamera, Frame, Head, PinholeCamera, Tag, Transform};
use image::GrayImage;
use nalgebra::{Point2, Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::VisionError;
use crate::fusion::HeadbandModel;
use crate::tag36h11::{TAG36H11_BORDER_WIDTH, TAG36H11_TOTAL_WIDTH, tag36h11_modules};

/// Rendering parameters. Intensities are reflectances in `[0, 1]` of full scale (255).
///
/// | name | default | range | purpose |
/// | --- | --- | --- | --- |
/// | `supersampling` | `4` | 1–16 | `n × n` samples a pixel (anti-aliasing) |
/// | `blur_sigma_px` | `0.6` | ≥ 0 | Gaussian blur σ after sampling, pixels (0: none) |
/// | `noise_sigma` | `2.0` | ≥ 0 | sensor noise σ, gray levels of 255 |
/// | `gradient` | `0.3` | 0–1 | illumination change across the image (a random direction per frame): ±gradient/2 about 1 |
/// | `background` | `0.3` | 0–1 | the scene behind the tags |
/// | `white` | `0.85` | 0–1 | a white module facing the light |
/// | `black` | `0.06` | 0–1 | a black module facing the light |
/// | `ambient` | `0.35` | 0–1 | the share of light that does not depend on a tag's angle to the camera (the rest falls as the cosine) |
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderParams {
    /// Samples per pixel along each axis.
    pub supersampling: u32,
    /// Blur σ, pixels.
    pub blur_sigma_px: f64,
    /// Noise σ, gray levels.
    pub noise_sigma: f64,
    /// Illumination gradient amplitude.
    pub gradient: f64,
    /// Background reflectance.
    pub background: f64,
    /// White reflectance.
    pub white: f64,
    /// Black reflectance.
    pub black: f64,
    /// Ambient share of the light.
    pub ambient: f64,
}

impl Default for RenderParams {
    fn default() -> Self {
        Self {
            supersampling: 4,
            blur_sigma_px: 0.6,
            noise_sigma: 2.0,
            gradient: 0.3,
            background: 0.3,
            white: 0.85,
            black: 0.06,
            ambient: 0.35,
        }
    }
}

impl RenderParams {
    /// Checks the ranges of the table.
    ///
    /// # Errors
    ///
    /// [`VisionError::InvalidParameter`] naming the parameter.
    pub fn check(&self) -> Result<(), VisionError> {
        if !(1..=16).contains(&self.supersampling) {
            return Err(VisionError::InvalidParameter {
                name: "supersampling",
                value: self.supersampling.to_string(),
                reason: "must be 1..=16".into(),
            });
        }
        for (name, value, max) in [
            ("blur_sigma_px", self.blur_sigma_px, 50.0),
            ("noise_sigma", self.noise_sigma, 255.0),
            ("gradient", self.gradient, 1.0),
            ("background", self.background, 1.0),
            ("white", self.white, 1.0),
            ("black", self.black, 1.0),
            ("ambient", self.ambient, 1.0),
        ] {
            if !(value.is_finite() && (0.0..=max).contains(&value)) {
                return Err(VisionError::InvalidParameter {
                    name,
                    value: value.to_string(),
                    reason: format!("must be in [0, {max}]"),
                });
            }
        }
        Ok(())
    }
}

/// A tag the camera sees in a rendered frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VisibleTag {
    /// The tag id.
    pub id: u32,
    /// Angle between the tag's outward normal and its line of sight to the camera, degrees.
    pub incidence_deg: f64,
    /// Size of the black border in the image (square root of its projected area), pixels.
    pub side_px: f64,
}

/// A rendered frame and what it shows.
#[derive(Debug, Clone)]
pub struct RenderedFrame {
    /// The 8-bit image.
    pub image: GrayImage,
    /// The front-facing tags whose whole printed square (white border included) is inside the
    /// image, by id.
    pub visible: Vec<VisibleTag>,
}

struct TagTexture<W: Frame> {
    id: u32,
    size_m: f64,
    world_from_tag: Transform<W, Tag>,
    modules: [[bool; TAG36H11_TOTAL_WIDTH]; TAG36H11_TOTAL_WIDTH],
}

/// A scene of tags placed anywhere in a world frame `W` (a car's cabin in the driver-camera
/// frame, a headband in the head frame), each a textured plane of its own size, that renders
/// seen from any camera at any pose.
///
/// Occlusion: back faces are culled, and the tags facing the camera are drawn far to near (by
/// the depth of their centres, the painter's algorithm), so a nearer tag covers a farther one;
/// this is exact for tags that do not cut through each other, which printed tags never do.
pub struct TagScene<W: Frame> {
    tags: Vec<TagTexture<W>>,
    params: RenderParams,
}

impl<W: Frame> std::fmt::Debug for TagScene<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TagScene")
            .field("frame", &W::NAME)
            .field("tags", &self.tags.len())
            .field("params", &self.params)
            .finish()
    }
}

impl<W: Frame> TagScene<W> {
    /// A scene of tags `(id, black-border edge in metres, world_from_tag)`.
    ///
    /// # Errors
    ///
    /// [`RenderParams::check`]'s, [`VisionError::UnknownTagId`] for a tag id outside tag36h11,
    /// and [`VisionError::InvalidParameter`] for a size that is not finite and positive.
    pub fn new(
        tags: impl IntoIterator<Item = (u32, f64, Transform<W, Tag>)>,
        params: RenderParams,
    ) -> Result<Self, VisionError> {
        params.check()?;
        let tags = tags
            .into_iter()
            .map(|(id, size_m, world_from_tag)| {
                if !(size_m.is_finite() && size_m > 0.0) {
                    return Err(VisionError::InvalidParameter {
                        name: "tag_size_m",
                        value: size_m.to_string(),
                        reason: format!("tag {id}: must be finite and > 0"),
                    });
                }
                Ok(TagTexture {
                    id,
                    size_m,
                    world_from_tag,
                    modules: tag36h11_modules(id)?,
                })
            })
            .collect::<Result<Vec<_>, VisionError>>()?;
        Ok(Self { tags, params })
    }

    /// The rendering parameters.
    pub fn params(&self) -> &RenderParams {
        &self.params
    }

    /// Renders the scene seen by `camera` at `camera_from_world`; `seed` drives the gradient
    /// direction and the noise.
    pub fn render<C: Frame>(
        &self,
        camera: &PinholeCamera,
        camera_from_world: &Transform<C, W>,
        seed: u64,
    ) -> RenderedFrame {
        let p = &self.params;
        let size = camera.image_size();
        let (w, h) = (size.width as usize, size.height as usize);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let direction: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let (gx, gy) = (direction.cos(), direction.sin());
        let light = |u: f64, v: f64| {
            1.0 + p.gradient * ((u / w as f64 - 0.5) * gx + (v / h as f64 - 0.5) * gy)
        };
        let mut buffer = vec![0.0f64; w * h];
        for j in 0..h {
            for i in 0..w {
                buffer[j * w + i] = p.background * light(i as f64 + 0.5, j as f64 + 0.5);
            }
        }
        let n = p.supersampling as usize;
        let samples = (n * n) as f64;
        let mut visible = Vec::new();
        // Far to near (painter's algorithm); ties keep the scene's order.
        let mut order: Vec<(usize, f64)> = self
            .tags
            .iter()
            .enumerate()
            .map(|(k, tag)| {
                let t = camera_from_world.compose(&tag.world_from_tag).translation();
                (k, t.norm())
            })
            .collect();
        order.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        for &(k, _) in &order {
            let tag = &self.tags[k];
            let module = tag.size_m / TAG36H11_BORDER_WIDTH as f64;
            let half_total = 0.5 * module * TAG36H11_TOTAL_WIDTH as f64;
            let half_border = 0.5 * tag.size_m;
            let camera_from_tag = camera_from_world.compose(&tag.world_from_tag);
            let r = camera_from_tag.rotation_matrix();
            let t = camera_from_tag.translation();
            let normal = r * Vector3::z(); // into the tag; the printed face looks along −normal
            // Back-face culling: the camera (at the origin) must be on the printed side.
            let facing = normal.dot(&t);
            if facing <= 0.0 {
                continue;
            }
            let cos_incidence = facing / t.norm();
            let shade = p.ambient + (1.0 - p.ambient) * cos_incidence;
            let project = |x: f64, y: f64| {
                camera.project(&camera_from_tag.transform_point(&Point3::new(x, y, 0.0)))
            };
            let outer: Option<Vec<Point2<f64>>> =
                [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
                    .iter()
                    .map(|&(x, y)| project(x * half_total, y * half_total))
                    .collect();
            let Some(outer) = outer else { continue };
            let border: Option<Vec<Point2<f64>>> =
                [(-1.0, 1.0), (1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)]
                    .iter()
                    .map(|&(x, y)| project(x * half_border, y * half_border))
                    .collect();
            if let Some(b) = border.filter(|_| outer.iter().all(|q| camera.contains(q))) {
                let mut twice_area = 0.0;
                for k in 0..4 {
                    let (a, c) = (b[k], b[(k + 1) % 4]);
                    twice_area += a.x * c.y - c.x * a.y;
                }
                visible.push(VisibleTag {
                    id: tag.id,
                    incidence_deg: cos_incidence.clamp(-1.0, 1.0).acos().to_degrees(),
                    side_px: (0.5 * twice_area.abs()).sqrt(),
                });
            }
            let x0 = outer
                .iter()
                .map(|q| q.x)
                .fold(f64::INFINITY, f64::min)
                .floor()
                .max(0.0) as usize;
            let x1 = (outer
                .iter()
                .map(|q| q.x)
                .fold(f64::NEG_INFINITY, f64::max)
                .ceil()
                .max(0.0) as usize)
                .min(w);
            let y0 = outer
                .iter()
                .map(|q| q.y)
                .fold(f64::INFINITY, f64::min)
                .floor()
                .max(0.0) as usize;
            let y1 = (outer
                .iter()
                .map(|q| q.y)
                .fold(f64::NEG_INFINITY, f64::max)
                .ceil()
                .max(0.0) as usize)
                .min(h);
            if x1 <= x0 || y1 <= y0 {
                continue;
            }
            // Undistorted normalized coordinates at the pixel corners of the box, interpolated
            // bilinearly inside each pixel (the lens map is smooth at this scale).
            let (bw, bh) = (x1 - x0 + 1, y1 - y0 + 1);
            let mut nodes = Vec::with_capacity(bw * bh);
            for j in 0..bh {
                for i in 0..bw {
                    let pixel = Point2::new((x0 + i) as f64, (y0 + j) as f64);
                    nodes.push(normalized(camera, &pixel));
                }
            }
            let (c0, c1) = (
                r.matrix().column(0).into_owned(),
                r.matrix().column(1).into_owned(),
            );
            let plane = normal.dot(&t);
            for j in y0..y1 {
                for i in x0..x1 {
                    let base = (j - y0) * bw + (i - x0);
                    let (Some(a), Some(b), Some(c), Some(d)) = (
                        nodes[base],
                        nodes[base + 1],
                        nodes[base + bw],
                        nodes[base + bw + 1],
                    ) else {
                        continue;
                    };
                    let mut hits = 0usize;
                    let mut sum = 0.0;
                    for sy in 0..n {
                        let fy = (sy as f64 + 0.5) / n as f64;
                        for sx in 0..n {
                            let fx = (sx as f64 + 0.5) / n as f64;
                            let x = (1.0 - fy) * ((1.0 - fx) * a.x + fx * b.x)
                                + fy * ((1.0 - fx) * c.x + fx * d.x);
                            let y = (1.0 - fy) * ((1.0 - fx) * a.y + fx * b.y)
                                + fy * ((1.0 - fx) * c.y + fx * d.y);
                            let ray = Vector3::new(x, y, 1.0);
                            let along = normal.dot(&ray);
                            if along <= 0.0 {
                                continue;
                            }
                            let offset = ray * (plane / along) - t;
                            let (tx, ty) = (c0.dot(&offset), c1.dot(&offset));
                            if tx.abs() >= half_total || ty.abs() >= half_total {
                                continue;
                            }
                            let col = ((tx + half_total) / module) as usize;
                            let row = ((ty + half_total) / module) as usize;
                            let white = tag.modules[row.min(9)][col.min(9)];
                            hits += 1;
                            sum += if white { p.white } else { p.black };
                        }
                    }
                    if hits > 0 {
                        let l = light(i as f64 + 0.5, j as f64 + 0.5);
                        let old = buffer[j * w + i];
                        let uncovered = (samples - hits as f64) / samples;
                        buffer[j * w + i] = old * uncovered + sum / samples * shade * l;
                    }
                }
            }
        }
        if p.blur_sigma_px > 0.0 {
            gaussian_blur(&mut buffer, w, h, p.blur_sigma_px);
        }
        let noise =
            Normal::new(0.0, p.noise_sigma.max(f64::MIN_POSITIVE)).expect("σ ≥ 0 was checked");
        let pixels: Vec<u8> = buffer
            .iter()
            .map(|&value| {
                let n = if p.noise_sigma > 0.0 {
                    noise.sample(&mut rng)
                } else {
                    0.0
                };
                (255.0 * value + n).round().clamp(0.0, 255.0) as u8
            })
            .collect();
        visible.sort_by_key(|v| v.id);
        RenderedFrame {
            image: GrayImage::from_raw(size.width, size.height, pixels).expect("w × h pixels"),
            visible,
        }
    }
}

/// Renders the headband seen by a camera: a [`TagScene`] in the head frame.
pub struct HeadbandRenderer {
    camera: PinholeCamera,
    scene: TagScene<Head>,
}

impl std::fmt::Debug for HeadbandRenderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HeadbandRenderer")
            .field("camera", &self.camera)
            .field("scene", &self.scene)
            .finish()
    }
}

impl HeadbandRenderer {
    /// A renderer of `model`'s tags seen by `camera`.
    ///
    /// # Errors
    ///
    /// [`RenderParams::check`]'s, and [`VisionError::UnknownTagId`] for a tag id outside
    /// tag36h11.
    pub fn new(
        camera: PinholeCamera,
        model: &HeadbandModel,
        params: RenderParams,
    ) -> Result<Self, VisionError> {
        let size = model.tag_size_m();
        let scene = TagScene::new(
            model
                .tags()
                .iter()
                .map(|(&id, &head_from_tag)| (id, size, head_from_tag)),
            params,
        )?;
        Ok(Self { camera, scene })
    }

    /// The camera.
    pub fn camera(&self) -> &PinholeCamera {
        &self.camera
    }

    /// Renders the headband at `camera_from_head`; `seed` drives the gradient direction and the
    /// noise.
    pub fn render(
        &self,
        camera_from_head: &Transform<DriverCamera, Head>,
        seed: u64,
    ) -> RenderedFrame {
        self.scene.render(&self.camera, camera_from_head, seed)
    }
}

/// Undistorted normalized coordinates of a pixel position, `None` where the lens model has
/// none.
fn normalized(camera: &PinholeCamera, pixel: &Point2<f64>) -> Option<Point2<f64>> {
    if camera.distortion().is_none() {
        return Some(camera.distorted_from_pixel(pixel));
    }
    let ray = camera.unproject(pixel).ok()?;
    Some(Point2::new(ray.x / ray.z, ray.y / ray.z))
}

/// Separable Gaussian blur with edge clamping, in place.
fn gaussian_blur(buffer: &mut [f64], w: usize, h: usize, sigma: f64) {
    let radius = (3.0 * sigma).ceil() as isize;
    let kernel: Vec<f64> = (-radius..=radius)
        .map(|k| (-(k * k) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let total: f64 = kernel.iter().sum();
    let kernel: Vec<f64> = kernel.iter().map(|k| k / total).collect();
    let mut tmp = vec![0.0; w * h];
    for j in 0..h {
        for i in 0..w {
            let mut acc = 0.0;
            for (k, weight) in kernel.iter().enumerate() {
                let x = (i as isize + k as isize - radius).clamp(0, w as isize - 1) as usize;
                acc += weight * buffer[j * w + x];
            }
            tmp[j * w + i] = acc;
        }
    }
    for j in 0..h {
        for i in 0..w {
            let mut acc = 0.0;
            for (k, weight) in kernel.iter().enumerate() {
                let y = (j as isize + k as isize - radius).clamp(0, h as isize - 1) as usize;
                acc += weight * tmp[y * w + i];
            }
            buffer[j * w + i] = acc;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gazemap_geometry::{Distortion, EulerAngles, HeadPose, ImageSize, Intrinsics};

    #[test]
    fn blur_preserves_the_mean_of_a_constant_and_spreads_an_impulse() {
        let mut constant = vec![0.5; 20 * 10];
        gaussian_blur(&mut constant, 20, 10, 1.3);
        assert!(constant.iter().all(|v| (v - 0.5).abs() < 1e-12));
        let mut impulse = vec![0.0; 21 * 21];
        impulse[10 * 21 + 10] = 1.0;
        gaussian_blur(&mut impulse, 21, 21, 1.0);
        let total: f64 = impulse.iter().sum();
        assert!((total - 1.0).abs() < 1e-12);
        // Second moment along u: σ² = 1.
        let var: f64 = (0..21 * 21)
            .map(|k| impulse[k] * ((k % 21) as f64 - 10.0).powi(2))
            .sum();
        assert!((var - 1.0).abs() < 0.01, "{var}");
    }

    #[test]
    fn a_near_tag_occludes_a_far_one_whatever_the_scene_order() {
        use gazemap_geometry::Camera;
        use nalgebra::{Isometry3, Translation3, UnitQuaternion};
        let camera = PinholeCamera::new(
            ImageSize {
                width: 200,
                height: 200,
            },
            Intrinsics {
                fx: 300.0,
                fy: 300.0,
                cx: 100.0,
                cy: 100.0,
            },
            Distortion::default(),
        )
        .unwrap();
        let params = RenderParams {
            blur_sigma_px: 0.0,
            noise_sigma: 0.0,
            gradient: 0.0,
            ..RenderParams::default()
        };
        let at = |z: f64| {
            Transform::<Camera, Tag>::from_isometry(Isometry3::from_parts(
                Translation3::new(0.0, 0.0, z),
                UnitQuaternion::identity(),
            ))
        };
        // Tag 1 (20 cm at 1 m) behind tag 2 (5 cm at 0.5 m): the near one covers 37 px.
        let far = (1, 0.2, at(1.0));
        let near = (2, 0.05, at(0.5));
        let render = |tags: Vec<(u32, f64, Transform<Camera, Tag>)>| {
            TagScene::new(tags, params)
                .unwrap()
                .render(&camera, &Transform::<Camera, Camera>::identity(), 1)
                .image
        };
        let both = render(vec![far, near]);
        assert_eq!(
            both,
            render(vec![near, far]),
            "draw order is by depth, not by list"
        );
        let near_only = render(vec![near]);
        let far_only = render(vec![far]);
        // Inside the near tag's printed square (±18 px about the centre) the image is the near
        // tag's; outside it, the far tag's.
        let mut differs_from_far = 0;
        for v in 85..115 {
            for u in 85..115 {
                assert_eq!(
                    both.get_pixel(u, v),
                    near_only.get_pixel(u, v),
                    "({u}, {v})"
                );
                differs_from_far += usize::from(both.get_pixel(u, v) != far_only.get_pixel(u, v));
            }
        }
        assert!(differs_from_far > 100, "{differs_from_far}");
        assert_eq!(both.get_pixel(40, 100), far_only.get_pixel(40, 100));
    }

    #[test]
    fn frames_are_reproducible_and_the_seed_changes_the_noise() {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../examples/headband.json"
        ))
        .unwrap();
        let headband =
            gazemap_formats::Headband::parse(std::path::Path::new("h.json"), &text).unwrap();
        let model = HeadbandModel::from_headband(&headband).unwrap();
        let camera = PinholeCamera::new(
            ImageSize {
                width: 320,
                height: 240,
            },
            Intrinsics {
                fx: 400.0,
                fy: 400.0,
                cx: 160.0,
                cy: 120.0,
            },
            Distortion::default(),
        )
        .unwrap();
        let renderer = HeadbandRenderer::new(camera, &model, RenderParams::default()).unwrap();
        let pose = HeadPose::new(
            Vector3::new(0.0, 0.0, 0.5),
            EulerAngles::from_degrees(0.0, 60.0, 0.0),
        )
        .camera_from_head();
        let a = renderer.render(&pose, 1);
        let b = renderer.render(&pose, 1);
        let c = renderer.render(&pose, 2);
        assert_eq!(a.image, b.image);
        assert_ne!(a.image, c.image);
        // Yaw 60° to the driver's right: the tags on the head's left (+x_H, even ids 2, 4, 6, 8)
        // face the camera, the right side's far tags (7 at azimuth −90°) are culled.
        let ids: Vec<u32> = a.visible.iter().map(|v| v.id).collect();
        assert!(
            ids.contains(&6) && ids.contains(&8) && !ids.contains(&7),
            "{ids:?}"
        );
        let t6 = a.visible.iter().find(|v| v.id == 6).unwrap();
        assert!(
            t6.incidence_deg < 25.0,
            "tag 6 at azimuth 67.5° is nearly frontal: {t6:?}"
        );
    }
}
