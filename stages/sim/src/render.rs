//! A software renderer for the top-down camera: an orthographic RGB image with Lambert shading and
//! cast shadows, a depth image, and the ground-truth rope mask.
//!
//! Each capsule is ray-cast only over the pixels of its bounding box, against a z-buffer of surface
//! heights, so the upper strand wins at a crossing; its shadow (cast along the light onto the table
//! plane) darkens the table and the lower strand, which makes crossings and lifted parts visible in
//! the RGB image as they are in the paper's Kinect images.

use ropeline_schemas::{CameraCalibration, ImageSize, PixelPoint, TablePoint};
use serde::{Deserialize, Serialize};

use crate::config::{ClampConfig, Rgb, SimConfig};

/// One rope segment as the renderer sees it: the points within `radius` of the segment `a`–`b`
/// (table frame, metres, z up from the table top).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capsule {
    pub a: [f64; 3],
    pub b: [f64; 3],
    pub radius: f64,
}

/// A camera frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RenderedFrame {
    pub size: ImageSize,
    /// `width · height · 3` bytes, row-major from the top-left, RGB.
    pub rgb: Vec<u8>,
    /// `width · height` distances from the camera along its axis, metres.
    pub depth_m: Vec<f32>,
    /// `width · height` flags: whether the pixel shows the rope (ground truth).
    pub rope_mask: Vec<bool>,
}

impl RenderedFrame {
    /// How many pixels show the rope (the paper resets when fewer than 1,000 are in view).
    pub fn rope_pixel_count(&self) -> usize {
        self.rope_mask.iter().filter(|&&m| m).count()
    }

    /// The colour at pixel `(x, y)`, or `None` outside the image.
    pub fn pixel(&self, x: u32, y: u32) -> Option<Rgb> {
        let i = self.index(x, y)?;
        Some([self.rgb[3 * i], self.rgb[3 * i + 1], self.rgb[3 * i + 2]])
    }

    /// The depth at pixel `(x, y)` in metres, or `None` outside the image.
    pub fn depth(&self, x: u32, y: u32) -> Option<f32> {
        self.index(x, y).map(|i| self.depth_m[i])
    }

    /// Whether pixel `(x, y)` shows the rope (`false` outside the image).
    pub fn is_rope(&self, x: u32, y: u32) -> bool {
        self.index(x, y).is_some_and(|i| self.rope_mask[i])
    }

    fn index(&self, x: u32, y: u32) -> Option<usize> {
        (x < self.size.width && y < self.size.height).then(|| y as usize * self.size.width as usize + x as usize)
    }
}

/// What is visible at a pixel, for the mask.
#[derive(Clone, Copy, PartialEq)]
enum Surface {
    Table,
    Clamp,
    Rope,
}

/// The renderer of one camera configuration; cheap to keep, reused for every frame.
#[derive(Debug, Clone)]
pub struct Renderer {
    size: ImageSize,
    calibration: CameraCalibration,
    /// Table-frame centre of every pixel, row-major, computed once.
    pixel_centres: Vec<(f64, f64)>,
    camera_height_m: f64,
    light: [f64; 3],
    ambient: f64,
    shadow_strength: f64,
    /// Shade of a lit surface facing straight up: colours are scaled so that it shows its own colour.
    flat_shade: f64,
    rope_colour: Rgb,
    table_colour: Rgb,
    clamp: ClampConfig,
}

impl Renderer {
    pub fn new(config: &SimConfig) -> Self {
        let calibration = config.calibration();
        let size = calibration.image;
        let pixel_centres = (0..size.height)
            .flat_map(|j| (0..size.width).map(move |i| (i, j)))
            .map(|(i, j)| {
                let t = calibration.to_table(PixelPoint::new(f64::from(i) + 0.5, f64::from(j) + 0.5));
                (t.x, t.y)
            })
            .collect();
        let [lx, ly, lz] = config.camera.light_direction;
        let norm = (lx * lx + ly * ly + lz * lz).sqrt().max(f64::MIN_POSITIVE);
        let light = [lx / norm, ly / norm, lz / norm];
        let ambient = config.camera.ambient;
        Self {
            size,
            calibration,
            pixel_centres,
            camera_height_m: config.camera.height_m,
            light,
            ambient,
            shadow_strength: config.camera.shadow_strength,
            flat_shade: (ambient + (1.0 - ambient) * light[2]).max(1e-6),
            rope_colour: config.rope.colour,
            table_colour: config.table.colour,
            clamp: config.table.clamp.clone(),
        }
    }

    pub fn size(&self) -> ImageSize {
        self.size
    }

    /// Draws the table, the clamp and the rope's capsules.
    pub fn render(&self, capsules: &[Capsule]) -> RenderedFrame {
        let n = self.size.pixel_count() as usize;
        let shadow = self.shadow_heights(capsules);
        let mut frame = Frame {
            rgb: vec![0; 3 * n],
            height: vec![0.0; n],
            surface: vec![Surface::Table; n],
        };
        self.draw_table(&mut frame, &shadow);
        self.draw_clamp(&mut frame);
        for c in capsules {
            self.draw_capsule(&mut frame, &shadow, c);
        }
        let camera = self.camera_height_m;
        RenderedFrame {
            size: self.size,
            rgb: frame.rgb,
            depth_m: frame.height.iter().map(|&z| (camera - z) as f32).collect(),
            rope_mask: frame.surface.iter().map(|&s| s == Surface::Rope).collect(),
        }
    }

    /// For every pixel, the height of the highest shadow caster whose shadow (cast along the light
    /// onto the table plane) covers it; `-inf` where nothing does.
    fn shadow_heights(&self, capsules: &[Capsule]) -> Vec<f64> {
        let mut shadow = vec![f64::NEG_INFINITY; self.size.pixel_count() as usize];
        for c in capsules {
            let (a, b) = (self.onto_table(c.a), self.onto_table(c.b));
            let (lo, hi) = footprint_bounds(a, b, c.radius);
            for idx in self.pixels_in(lo, hi) {
                let (x, y) = self.pixel_centres[idx];
                let (t, d2) = closest_on_segment_2d((x, y), a, b);
                if d2 <= c.radius * c.radius {
                    let caster = c.a[2] + t * (c.b[2] - c.a[2]);
                    shadow[idx] = shadow[idx].max(caster);
                }
            }
        }
        self.clamp_shadow(&mut shadow);
        shadow
    }

    fn clamp_shadow(&self, shadow: &mut [f64]) {
        let k = &self.clamp;
        // The block's top edge lands this far along the table; its shadow spans base to top.
        let reach = k.height_m / self.light[2];
        let offset = (-self.light[0] * reach / 2.0, -self.light[1] * reach / 2.0);
        let grow = reach * self.light[0].hypot(self.light[1]) / 2.0;
        let block = ClampFootprint::new(k, offset, grow);
        for idx in self.pixels_in(block.lo, block.hi) {
            if block.contains(self.pixel_centres[idx]) {
                shadow[idx] = shadow[idx].max(k.height_m);
            }
        }
    }

    /// Where a point's shadow falls on the table plane.
    fn onto_table(&self, p: [f64; 3]) -> (f64, f64) {
        let s = p[2].max(0.0) / self.light[2];
        (p[0] - self.light[0] * s, p[1] - self.light[1] * s)
    }

    fn draw_table(&self, frame: &mut Frame, shadow: &[f64]) {
        let lit = self.shade([0.0, 0.0, 1.0], false);
        let dark = self.shade([0.0, 0.0, 1.0], true);
        let (lit, dark) = (scale(self.table_colour, lit), scale(self.table_colour, dark));
        for (idx, &caster) in shadow.iter().enumerate() {
            let colour = if is_shadowed(caster, 0.0) { dark } else { lit };
            frame.rgb[3 * idx..3 * idx + 3].copy_from_slice(&colour);
        }
    }

    fn draw_clamp(&self, frame: &mut Frame) {
        // The block's top is the highest thing near it, so it is never in shadow.
        let k = &self.clamp;
        let block = ClampFootprint::new(k, (0.0, 0.0), 0.0);
        let colour = scale(k.colour, self.shade([0.0, 0.0, 1.0], false));
        for idx in self.pixels_in(block.lo, block.hi) {
            if block.contains(self.pixel_centres[idx]) && k.height_m > frame.height[idx] {
                frame.set(idx, k.height_m, Surface::Clamp, colour);
            }
        }
    }

    fn draw_capsule(&self, frame: &mut Frame, shadow: &[f64], c: &Capsule) {
        let (lo, hi) = footprint_bounds((c.a[0], c.a[1]), (c.b[0], c.b[1]), c.radius);
        let top = self.camera_height_m;
        for idx in self.pixels_in(lo, hi) {
            let (x, y) = self.pixel_centres[idx];
            let Some((z, normal)) = ray_down_capsule([x, y, top], c) else {
                continue;
            };
            if z <= frame.height[idx] {
                continue;
            }
            let colour = scale(self.rope_colour, self.shade(normal, is_shadowed(shadow[idx], z)));
            frame.set(idx, z, Surface::Rope, colour);
        }
    }

    /// Lambert shading, normalised so a lit surface facing up keeps its own colour.
    fn shade(&self, normal: [f64; 3], shadowed: bool) -> f64 {
        let lambert = dot(normal, self.light).max(0.0);
        let direct = if shadowed { 1.0 - self.shadow_strength } else { 1.0 };
        (self.ambient + (1.0 - self.ambient) * lambert * direct) / self.flat_shade
    }

    /// Row-major indices of the pixels whose centres may lie in the table-frame box `lo`–`hi`.
    fn pixels_in(&self, lo: (f64, f64), hi: (f64, f64)) -> impl Iterator<Item = usize> + use<> {
        let corners = [(lo.0, lo.1), (hi.0, lo.1), (lo.0, hi.1), (hi.0, hi.1)]
            .map(|(x, y)| self.calibration.to_pixel(TablePoint::new(x, y)));
        let (w, h) = (self.size.width as i64, self.size.height as i64);
        let range = |f: fn(&PixelPoint) -> f64, max: i64| {
            let lo = corners.iter().map(f).fold(f64::INFINITY, f64::min);
            let hi = corners.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
            if !(lo.is_finite() && hi.is_finite()) {
                return (0, 0);
            }
            let first = (lo.floor() as i64 - 1).clamp(0, max);
            let end = (hi.ceil() as i64 + 1).clamp(0, max);
            (first, end)
        };
        let (x0, x1) = range(|p| p.x, w);
        let (y0, y1) = range(|p| p.y, h);
        (y0..y1).flat_map(move |j| (x0..x1).map(move |i| (j * w + i) as usize))
    }
}

/// The image being drawn: colour, surface height (z-buffer) and what is visible.
struct Frame {
    rgb: Vec<u8>,
    height: Vec<f64>,
    surface: Vec<Surface>,
}

impl Frame {
    fn set(&mut self, idx: usize, z: f64, surface: Surface, colour: Rgb) {
        self.height[idx] = z;
        self.surface[idx] = surface;
        self.rgb[3 * idx..3 * idx + 3].copy_from_slice(&colour);
    }
}

/// The clamp block's rectangle on the table, in its own frame.
struct ClampFootprint {
    centre: (f64, f64),
    axis: (f64, f64),
    half: (f64, f64),
    lo: (f64, f64),
    hi: (f64, f64),
}

impl ClampFootprint {
    fn new(k: &ClampConfig, offset: (f64, f64), grow: f64) -> Self {
        let axis = (k.direction_rad.cos(), k.direction_rad.sin());
        // The block sits over the rope's first half segment: centred on the clamped end, a bit
        // toward the rope.
        let centre = (k.x_m + offset.0, k.y_m + offset.1);
        let half = (k.length_m / 2.0 + grow, k.width_m / 2.0 + grow);
        let r = half.0.hypot(half.1);
        Self {
            centre,
            axis,
            half,
            lo: (centre.0 - r, centre.1 - r),
            hi: (centre.0 + r, centre.1 + r),
        }
    }

    fn contains(&self, (x, y): (f64, f64)) -> bool {
        let (dx, dy) = (x - self.centre.0, y - self.centre.1);
        let along = dx * self.axis.0 + dy * self.axis.1;
        let across = -dx * self.axis.1 + dy * self.axis.0;
        along.abs() <= self.half.0 && across.abs() <= self.half.1
    }
}

/// A receiver at height `z` is in shadow when a caster passes clearly above it (by half a rope
/// radius or so), so that a capsule never shadows its own top.
fn is_shadowed(caster_height: f64, receiver_height: f64) -> bool {
    caster_height > receiver_height + 1e-3
}

fn footprint_bounds(a: (f64, f64), b: (f64, f64), r: f64) -> ((f64, f64), (f64, f64)) {
    (
        (a.0.min(b.0) - r, a.1.min(b.1) - r),
        (a.0.max(b.0) + r, a.1.max(b.1) + r),
    )
}

/// Parameter of the point of segment `a`–`b` closest to `p`, and the squared distance to it.
fn closest_on_segment_2d(p: (f64, f64), a: (f64, f64), b: (f64, f64)) -> (f64, f64) {
    let (bx, by) = (b.0 - a.0, b.1 - a.1);
    let (px, py) = (p.0 - a.0, p.1 - a.1);
    let len2 = bx * bx + by * by;
    let t = if len2 > 0.0 {
        ((px * bx + py * by) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (dx, dy) = (px - t * bx, py - t * by);
    (t, dx * dx + dy * dy)
}

/// The first point a ray from `origin` straight down meets the capsule: its height and the
/// surface normal there.
fn ray_down_capsule(origin: [f64; 3], c: &Capsule) -> Option<(f64, [f64; 3])> {
    let t = ray_capsule_distance(origin, [0.0, 0.0, -1.0], c)?;
    let p = [origin[0], origin[1], origin[2] - t];
    let ba = sub(c.b, c.a);
    let baba = dot(ba, ba);
    let s = if baba > 0.0 {
        (dot(sub(p, c.a), ba) / baba).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let axis_point = [c.a[0] + s * ba[0], c.a[1] + s * ba[1], c.a[2] + s * ba[2]];
    let n = sub(p, axis_point);
    let len = dot(n, n).sqrt();
    let normal = if len > 0.0 {
        [n[0] / len, n[1] / len, n[2] / len]
    } else {
        [0.0, 0.0, 1.0]
    };
    Some((p[2], normal))
}

/// Distance along a unit ray to its first hit with a capsule (Íñigo Quílez's closed form).
fn ray_capsule_distance(ro: [f64; 3], rd: [f64; 3], c: &Capsule) -> Option<f64> {
    let (pa, pb, r) = (c.a, c.b, c.radius);
    let ba = sub(pb, pa);
    let oa = sub(ro, pa);
    let baba = dot(ba, ba);
    let bard = dot(ba, rd);
    let baoa = dot(ba, oa);
    let rdoa = dot(rd, oa);
    let oaoa = dot(oa, oa);
    let a = baba - bard * bard;
    if a <= 1e-12 * baba.max(1e-300) {
        // The axis is parallel to the ray: only the end caps can be the first hit.
        return [pa, pb]
            .iter()
            .filter_map(|&centre| ray_sphere_distance(ro, rd, centre, r))
            .reduce(f64::min);
    }
    let b = baba * rdoa - baoa * bard;
    let cc = baba * oaoa - baoa * baoa - r * r * baba;
    let h = b * b - a * cc;
    if h < 0.0 {
        return None;
    }
    let t = (-b - h.sqrt()) / a;
    let y = baoa + t * bard;
    if y > 0.0 && y < baba {
        return Some(t);
    }
    ray_sphere_distance(ro, rd, if y <= 0.0 { pa } else { pb }, r)
}

fn ray_sphere_distance(ro: [f64; 3], rd: [f64; 3], centre: [f64; 3], r: f64) -> Option<f64> {
    let oc = sub(ro, centre);
    let b = dot(rd, oc);
    let c = dot(oc, oc) - r * r;
    let h = b * b - c;
    (h > 0.0).then(|| -b - h.sqrt())
}

fn scale(colour: Rgb, shade: f64) -> Rgb {
    colour.map(|c| (f64::from(c) * shade).round().clamp(0.0, 255.0) as u8)
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat(x0: f64, y0: f64, x1: f64, y1: f64, z: f64, r: f64) -> Capsule {
        Capsule {
            a: [x0, y0, z],
            b: [x1, y1, z],
            radius: r,
        }
    }

    fn pixel_of(renderer: &Renderer, x: f64, y: f64) -> (u32, u32) {
        let p = renderer.calibration.to_pixel(TablePoint::new(x, y));
        (p.x as u32, p.y as u32)
    }

    #[test]
    fn ray_hits_the_top_of_a_lying_capsule() {
        let c = flat(-0.1, 0.0, 0.1, 0.0, 0.01, 0.01);
        let (z, n) = ray_down_capsule([0.0, 0.0, 1.0], &c).unwrap();
        assert!((z - 0.02).abs() < 1e-9);
        assert!((n[2] - 1.0).abs() < 1e-9);
        // Beyond the end, the cap.
        let (z, n) = ray_down_capsule([0.105, 0.0, 1.0], &c).unwrap();
        assert!(z > 0.01 && z < 0.02 && n[0] > 0.0);
        assert!(ray_down_capsule([0.0, 0.02, 1.0], &c).is_none());
        // A vertical capsule is hit on its top cap.
        let v = Capsule {
            a: [0.0, 0.0, 0.01],
            b: [0.0, 0.0, 0.05],
            radius: 0.01,
        };
        assert!((ray_down_capsule([0.0, 0.0, 1.0], &v).unwrap().0 - 0.06).abs() < 1e-9);
    }

    #[test]
    fn rope_on_table_is_rope_coloured_closer_and_masked() {
        let config = SimConfig::default();
        let renderer = Renderer::new(&config);
        let r = 0.0065;
        let frame = renderer.render(&[flat(-0.2, 0.1, 0.2, 0.1, r, r)]);
        let (px, py) = pixel_of(&renderer, 0.0, 0.1);
        let rope = frame.pixel(px, py).unwrap();
        assert!(rope[0] > 150 && rope[1] < 80 && rope[2] < 80, "{rope:?}");
        assert!(frame.is_rope(px, py));
        let (tx, ty) = pixel_of(&renderer, 0.0, -0.2);
        let table = frame.pixel(tx, ty).unwrap();
        assert_eq!(table, config.table.colour);
        assert!(!frame.is_rope(tx, ty));
        assert!(frame.depth(px, py).unwrap() < frame.depth(tx, ty).unwrap() - 0.01);
        assert!((frame.depth(tx, ty).unwrap() - 1.0).abs() < 1e-6);
        // The mask covers about the rope's footprint: 0.413 m × 1.3 cm.
        let expected = (0.4 + 2.0 * r) * 2.0 * r / (0.9_f64 / 240.0).powi(2);
        let count = frame.rope_pixel_count() as f64;
        assert!((count - expected).abs() < 0.2 * expected, "{count} vs {expected}");
    }

    #[test]
    fn the_upper_strand_shows_at_a_crossing_and_shadows_the_lower() {
        let renderer = Renderer::new(&SimConfig::default());
        let r = 0.0065;
        let lower = flat(-0.2, 0.0, 0.2, 0.0, r, r);
        let upper = flat(0.0, -0.2, 0.0, 0.2, 3.0 * r, r);
        // Draw order must not matter.
        for capsules in [[lower, upper], [upper, lower]] {
            let frame = renderer.render(&capsules);
            let (px, py) = pixel_of(&renderer, 0.0, 0.0);
            let depth = frame.depth(px, py).unwrap();
            assert!((f64::from(depth) - (1.0 - 4.0 * r)).abs() < 1e-3, "{depth}");
            assert!(frame.is_rope(px, py));
        }
        let frame = renderer.render(&[lower, upper]);
        // The shadow of the upper strand falls on the lower one (light from -x, +y).
        let lit = frame
            .pixel(pixel_of(&renderer, -0.1, 0.0).0, pixel_of(&renderer, -0.1, 0.0).1)
            .unwrap();
        let (sx, sy) = pixel_of(&renderer, 0.4 * 2.5 * r + 0.004, 0.0);
        let shaded = frame.pixel(sx, sy).unwrap();
        assert!(shaded[0] < lit[0], "shaded {shaded:?} lit {lit:?}");
    }

    #[test]
    fn the_clamp_is_grey_and_not_rope() {
        let config = SimConfig::default();
        let renderer = Renderer::new(&config);
        let k = &config.table.clamp;
        let r = config.rope.radius_m;
        let frame = renderer.render(&[flat(k.x_m, k.y_m, k.x_m + 0.1, k.y_m, r, r)]);
        let (px, py) = pixel_of(&renderer, k.x_m, k.y_m);
        assert_eq!(frame.pixel(px, py).unwrap(), k.colour);
        assert!(!frame.is_rope(px, py));
        assert!((f64::from(frame.depth(px, py).unwrap()) - (1.0 - k.height_m)).abs() < 1e-6);
    }
}
