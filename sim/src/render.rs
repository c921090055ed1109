//! The software renderer: one camera, one instant, into RGB, depth and
//! object-id buffers.
//!
//! Passes, in order:
//!
//! 1. **Ground** — for every pixel, the ray meets the road plane (Z = 0) or
//!    the terrain (Z = −6) or the sky. Road markings (divider, landmarks)
//!    are box-filtered over the pixel's footprint on the deck, so their
//!    edges are anti-aliased and sub-pixel motion of the camera moves them
//!    smoothly — what optical flow needs. Asphalt texture is a seeded tile,
//!    faded out where a pixel covers more than its grain.
//! 2. **Shadows** — every caster's points are projected along the sun onto
//!    Z = 0; the convex hull is drawn into a mask; masked road pixels keep
//!    only the ambient light.
//! 3. **Geometry** — curbs and vehicles as flat-shaded (Lambert) triangles,
//!    clipped at the near plane (nothing behind the camera is ever drawn),
//!    back-faces culled, depth-tested.
//! 4. **Lens and sensor** — optional Brown–Conrady distortion (remap),
//!    optional blur, sensor noise, quantisation.
//!
//! Pixel centres are at integer coordinates (OpenCV's convention).

use crate::bridge::*;
use crate::camera::{CameraModel, CameraPose};
use crate::math::{convex_hull, v3, Vec3};
use crate::mesh::{self, Tri, VehicleInstance, ID_CURB, ID_ROAD, ID_SKY, ID_TERRAIN};
use crate::rng::Rng;

/// Appearance of a render: light, road, sensor. [`Look::default`] is the
/// thesis scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Look {
    /// Sun azimuth from +X towards +Y, and elevation, degrees.
    pub sun_azimuth_deg: f64,
    pub sun_elevation_deg: f64,
    pub sun_rgb: [f32; 3],
    /// Multiplies all light.
    pub intensity: f32,
    /// Share of light that is ambient (reaches shadowed faces).
    pub ambient: f32,
    pub road_rgb: [f32; 3],
    /// Asphalt texture amplitude in grey levels.
    pub road_texture: f32,
    pub texture_seed: u64,
    /// Sensor noise, one sigma, grey levels.
    pub noise_sigma: f32,
    /// Blur radius in pixels (0 = sharp).
    pub blur_px: f32,
}

impl Default for Look {
    fn default() -> Self {
        Self {
            sun_azimuth_deg: 50.0,
            sun_elevation_deg: 50.0,
            sun_rgb: [255.0, 244.0, 214.0],
            intensity: 1.0,
            ambient: 0.4,
            road_rgb: ROAD_RGB,
            road_texture: 5.0,
            texture_seed: 0,
            noise_sigma: 1.0,
            blur_px: 0.0,
        }
    }
}

impl Look {
    /// Unit vector towards the sun.
    pub fn sun_dir(&self) -> Vec3 {
        let (sa, ca) = self.sun_azimuth_deg.to_radians().sin_cos();
        let (se, ce) = self.sun_elevation_deg.to_radians().sin_cos();
        v3(ce * ca, ce * sa, se)
    }

    /// The deck side the sun shines from (N is +Y), what a node's
    /// `[tires] sun_side` is set to; `None` with the sun over the deck's
    /// axis.
    pub fn sun_side(&self) -> Option<deckwatch_proto::Side> {
        let y = self.sun_dir().y;
        if y > 1e-9 {
            Some(deckwatch_proto::Side::N)
        } else if y < -1e-9 {
            Some(deckwatch_proto::Side::S)
        } else {
            None
        }
    }

    /// Light factor of a surface with normal `n`, normalised so that the
    /// sunlit deck shows its albedo times the sun's colour.
    /// (`l`: [`Look::sun_dir`], computed once for all of a band's triangles.)
    fn shade(&self, l: Vec3, n: Vec3) -> f32 {
        let a = f64::from(self.ambient);
        let deck = a + (1.0 - a) * l.z.max(0.05);
        ((a + (1.0 - a) * n.dot(l).max(0.0)) / deck) as f32 * self.intensity
    }

    fn shadow_factor(&self) -> f32 {
        let l = self.sun_dir();
        let a = f64::from(self.ambient);
        (a / (a + (1.0 - a) * l.z.max(0.05))) as f32
    }

    fn lit(&self, albedo: [f32; 3], factor: f32) -> [f32; 3] {
        std::array::from_fn(|c| albedo[c] * self.sun_rgb[c] / 255.0 * factor)
    }
}

/// One rendered image with its depth (metres along the optical axis;
/// infinite for sky) and object ids (see [`crate::mesh`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
    pub depth: Vec<f32>,
    pub id: Vec<u16>,
    /// 1 where the road lies in a vehicle's cast shadow, else 0.
    pub shadow: Vec<u8>,
}

const ZNEAR: f64 = 0.05;

/// A vehicle is drawn in a rolling-shutter band this many rows beyond the
/// rows it spans at the readout's two ends ([`Renderer::render_rolling`]).
pub const BAND_REACH_MARGIN_ROWS: f64 = 4.0;
const TEX_SIZE: usize = 256;
const TEX_CELL: f32 = 0.04;
const NOISE_TABLE: usize = 1 << 16;

pub struct Renderer {
    pub model: CameraModel,
    image: Image,
    mask: Vec<u8>,
    tris: Vec<Tri>,
    casters: Vec<Vec<Vec3>>,
    texture: Vec<f32>,
    texture_seed: Option<u64>,
    noise: Vec<f32>,
    /// The noise table scaled by the last sigma used, in grey levels.
    noise_scaled: (f32, Vec<i16>),
    /// For distortion: source pixel (ideal image) of every output pixel.
    remap: Option<Vec<(f32, f32)>>,
    scratch: Vec<u8>,
    row_scratch: RowGeo,
}

/// One image row's rays against the road plane, structure-of-arrays so the
/// arithmetic vectorises: `q = 1/dz` of the ray (non-negative: no hit),
/// depth `t`, the point `(x, y)`, the half-extents `hx, hy` of the pixel's
/// footprint there (from the derivatives of the intersection), and the
/// texture value.
#[derive(Debug, Clone, Default)]
struct RowGeo {
    q: Vec<f32>,
    t: Vec<f32>,
    x: Vec<f32>,
    y: Vec<f32>,
    hx: Vec<f32>,
    hy: Vec<f32>,
    /// ∂(x, y)/∂u and ∂(x, y)/∂v: the pixel's footprint as a parallelogram.
    xu: Vec<f32>,
    yu: Vec<f32>,
    xv: Vec<f32>,
    yv: Vec<f32>,
    tex: Vec<f32>,
}

impl RowGeo {
    fn resize(&mut self, w: usize) {
        for v in [
            &mut self.q,
            &mut self.t,
            &mut self.x,
            &mut self.y,
            &mut self.hx,
            &mut self.hy,
            &mut self.xu,
            &mut self.yu,
            &mut self.xv,
            &mut self.yv,
            &mut self.tex,
        ] {
            v.resize(w, 0.0);
        }
    }

    /// Ray of pixel `i` is `a + i·du` (camera centre `c`), `dv` the step to
    /// the next row.
    #[inline(never)]
    fn compute(&mut self, ax: f32, ay: f32, az: f32, du: [f32; 3], dv: [f32; 3], c: [f32; 3]) {
        let n = self.q.len();
        let (q, t, x, y) = (
            &mut self.q[..n],
            &mut self.t[..n],
            &mut self.x[..n],
            &mut self.y[..n],
        );
        let (hx, hy) = (&mut self.hx[..n], &mut self.hy[..n]);
        let (jxu, jyu) = (&mut self.xu[..n], &mut self.yu[..n]);
        let (jxv, jyv) = (&mut self.xv[..n], &mut self.yv[..n]);
        for i in 0..n {
            let fi = i as f32;
            let (dx, dy, dz) = (ax + fi * du[0], ay + fi * du[1], az + fi * du[2]);
            let qi = 1.0 / dz;
            let ti = -c[2] * qi;
            let xi = c[0] + ti * dx;
            let yi = c[1] + ti * dy;
            let rx = (xi - c[0]) * qi;
            let ry = (yi - c[1]) * qi;
            let xu = ti * du[0] - rx * du[2];
            let yu = ti * du[1] - ry * du[2];
            let xv = ti * dv[0] - rx * dv[2];
            let yv = ti * dv[1] - ry * dv[2];
            q[i] = qi;
            t[i] = ti;
            x[i] = xi;
            y[i] = yi;
            hx[i] = 0.5 * (xu.abs() + xv.abs()) + 1e-6;
            hy[i] = 0.5 * (yu.abs() + yv.abs()) + 1e-6;
            jxu[i] = xu;
            jyu[i] = yu;
            jxv[i] = xv;
            jyv[i] = yv;
        }
    }
}

/// Rounds to the nearest level. (`f32::round` is a libm call without
/// SSE4.1; adding one half and truncating is the same for non-negative
/// values and compiles to two instructions.)
#[inline]
fn clamp_u8(x: f32) -> u8 {
    (x.clamp(0.0, 255.0) + 0.5) as u8
}

/// `floor` for the coordinate ranges used here (|x| < 2²³), without libm.
#[inline]
fn floor_i(x: f32) -> i64 {
    let i = x as i64;
    if (i as f32) > x {
        i - 1
    } else {
        i
    }
}

/// Share of a pixel's footprint — the parallelogram `(x, y) + a·(xu, yu) +
/// b·(xv, yv)`, `a, b ∈ [−½, ½]` — inside the rectangle `[x0, x1] × [y0, y1]`,
/// by 8×8 stratified samples: a box filter over the true pixel, so that an
/// edge's rendered profile does not depend on its sub-pixel phase.
#[inline]
fn footprint_cover(f: &[f32; 6], x0: f32, x1: f32, y0: f32, y1: f32) -> f32 {
    const S: [f32; 8] = [
        -0.4375, -0.3125, -0.1875, -0.0625, 0.0625, 0.1875, 0.3125, 0.4375,
    ];
    let [x, y, xu, yu, xv, yv] = *f;
    let mut n = 0u32;
    for b in S {
        let (rx, ry) = (x + b * xv, y + b * yv);
        for a in S {
            let (px, py) = (rx + a * xu, ry + a * yu);
            n += u32::from(px >= x0 && px <= x1 && py >= y0 && py <= y1);
        }
    }
    n as f32 / 64.0
}

/// Length of `[a0, a1] ∩ [c − h, c + h]` over `2h`: the share of a pixel
/// footprint of half-width `h` centred at `c` that an interval covers.
#[inline]
fn cover(a0: f32, a1: f32, c: f32, h: f32) -> f32 {
    ((a1.min(c + h) - a0.max(c - h)) * (0.5 / h)).clamp(0.0, 1.0)
}

impl Renderer {
    pub fn new(model: CameraModel) -> Self {
        let (w, h) = (model.width as usize, model.height as usize);
        let mut rng = Rng::new("sensor-noise-table", 0, 0);
        let noise = (0..NOISE_TABLE).map(|_| rng.normal() as f32).collect();
        let remap = (!model.distortion.is_zero()).then(|| distortion_map(&model));
        Self {
            model,
            image: Image {
                width: w,
                height: h,
                rgb: vec![0; w * h * 3],
                depth: vec![f32::INFINITY; w * h],
                id: vec![0; w * h],
                shadow: vec![0; w * h],
            },
            mask: vec![0; w * h],
            tris: Vec::new(),
            casters: Vec::new(),
            texture: Vec::new(),
            texture_seed: None,
            noise,
            noise_scaled: (f32::NAN, Vec::new()),
            remap,
            scratch: Vec::new(),
            row_scratch: RowGeo::default(),
        }
    }

    pub fn image(&self) -> &Image {
        &self.image
    }

    /// Renders the scene at one instant (a global shutter); `noise_seed`
    /// selects this frame's sensor noise.
    pub fn render(
        &mut self,
        pose: &CameraPose,
        vehicles: &[VehicleInstance<'_>],
        look: &Look,
        noise_seed: u64,
    ) -> &Image {
        self.start(look);
        let numbered: Vec<(usize, &VehicleInstance<'_>)> = vehicles.iter().enumerate().collect();
        self.draw_rows(pose, &numbered, look, 0..self.image.height);
        self.finish(look, noise_seed)
    }

    /// Renders the scene under a rolling shutter: the image is drawn in
    /// bands of at most `band_rows` rows, each from the scene `scene(row)`
    /// returns for the band's middle row (a fractional row for bands of
    /// even height): the camera's pose and the vehicles, each with a number
    /// that stays its own in every band (its object ids), when that row was
    /// exposed. A vehicle is drawn only in the bands its rows (with its
    /// shadow) can reach: the rows it spans at the first and last row's
    /// times, widened by [`BAND_REACH_MARGIN_ROWS`].
    pub fn render_rolling<'v>(
        &mut self,
        look: &Look,
        noise_seed: u64,
        band_rows: usize,
        mut scene: impl FnMut(f64) -> (CameraPose, Vec<(usize, VehicleInstance<'v>)>),
    ) -> &Image {
        self.start(look);
        let h = self.image.height;
        let band_rows = band_rows.clamp(1, h.max(1));
        let last = (h.max(1) - 1) as f64;
        // Where each vehicle can be, from its rows at both ends of the readout.
        let (top_pose, top) = scene(0.0);
        let (bottom_pose, bottom) = scene(last);
        let mut reach: Vec<(usize, f64, f64)> = Vec::new();
        for (pose, vehicles) in [(&top_pose, &top), (&bottom_pose, &bottom)] {
            for (i, v) in vehicles {
                let (lo, hi) = self.rows_of(pose, *i, v, look);
                match reach.iter_mut().find(|r| r.0 == *i) {
                    Some(r) => {
                        r.1 = r.1.min(lo);
                        r.2 = r.2.max(hi);
                    }
                    None => reach.push((*i, lo, hi)),
                }
            }
        }
        let mut r0 = 0;
        while r0 < h {
            let r1 = (r0 + band_rows).min(h);
            let (pose, vehicles) = scene((r0 + r1 - 1) as f64 / 2.0);
            let drawn: Vec<(usize, &VehicleInstance<'_>)> = vehicles
                .iter()
                .filter(|(i, _)| {
                    // A vehicle absent at both ends is drawn wherever it is.
                    reach.iter().find(|r| r.0 == *i).is_none_or(|r| {
                        r.2 + BAND_REACH_MARGIN_ROWS >= r0 as f64
                            && r.1 - BAND_REACH_MARGIN_ROWS <= (r1 - 1) as f64
                    })
                })
                .map(|(i, v)| (*i, v))
                .collect();
            self.draw_rows(&pose, &drawn, look, r0..r1);
            r0 = r1;
        }
        self.finish(look, noise_seed)
    }

    fn start(&mut self, look: &Look) {
        if self.texture_seed != Some(look.texture_seed) {
            self.texture = road_texture(look.texture_seed);
            self.texture_seed = Some(look.texture_seed);
        }
    }

    /// Ground, shadows and geometry of image rows `rows` from one instant.
    /// (Vehicles with the numbers of their object ids.)
    fn draw_rows(
        &mut self,
        pose: &CameraPose,
        vehicles: &[(usize, &VehicleInstance<'_>)],
        look: &Look,
        rows: std::ops::Range<usize>,
    ) {
        self.ground(pose, look, rows.clone());
        self.tris.clear();
        mesh::curb_tris(&mut self.tris);
        for &(i, v) in vehicles {
            mesh::vehicle_tris(&mut self.tris, i, v);
        }
        self.shadows(pose, look, rows.clone());
        let tris = std::mem::take(&mut self.tris);
        let sun = look.sun_dir();
        for t in &tris {
            let rgb = look.lit(t.rgb, look.shade(sun, t.normal));
            self.raster_tri(
                pose,
                t,
                [clamp_u8(rgb[0]), clamp_u8(rgb[1]), clamp_u8(rgb[2])],
                &rows,
            );
        }
        self.tris = tris;
    }

    fn finish(&mut self, look: &Look, noise_seed: u64) -> &Image {
        if self.remap.is_some() {
            self.distort();
        }
        if look.blur_px > 0.0 {
            self.blur(look.blur_px);
        }
        self.sensor_noise(look.noise_sigma, noise_seed);
        &self.image
    }

    /// The image rows (fractional, unclamped) vehicle `v` (drawn as the
    /// `i`-th) and its shadow span from `pose`; the whole image when any of
    /// it is behind the camera.
    fn rows_of(
        &mut self,
        pose: &CameraPose,
        i: usize,
        v: &VehicleInstance<'_>,
        look: &Look,
    ) -> (f64, f64) {
        let mut tris = std::mem::take(&mut self.tris);
        tris.clear();
        mesh::vehicle_tris(&mut tris, i, v);
        let l = look.sun_dir();
        let mut span = Some((f64::INFINITY, f64::NEG_INFINITY));
        let points = tris.iter().flat_map(|t| t.p).flat_map(|p| {
            let shadow = (l.z > 0.05).then(|| {
                let [x, y] = along_sun(l, p);
                v3(x, y, 0.0)
            });
            std::iter::once(p).chain(shadow)
        });
        for q in points {
            let c = pose.to_cam(q);
            if c.z < ZNEAR {
                span = None;
                break;
            }
            let row = self.to_screen(c)[1];
            span = span.map(|(lo, hi)| (lo.min(row), hi.max(row)));
        }
        self.tris = tris;
        span.unwrap_or((f64::NEG_INFINITY, f64::INFINITY))
    }

    #[inline(never)]
    fn ground(&mut self, pose: &CameraPose, look: &Look, rows: std::ops::Range<usize>) {
        let k = self.model.intrinsics;
        let (w, h) = (self.image.width, self.image.height);
        let r = pose.world_from_cam;
        let c = pose.position;
        let du = r.mul_vec(v3(1.0 / k.fx, 0.0, 0.0));
        let dv = r.mul_vec(v3(0.0, 1.0 / k.fy, 0.0));
        let (cx, cy, cz) = (c.x as f32, c.y as f32, c.z as f32);
        let (dux, duy, duz) = (du.x as f32, du.y as f32, du.z as f32);
        let (dvx, dvy, dvz) = (dv.x as f32, dv.y as f32, dv.z as f32);
        let road = look.lit(look.road_rgb, 1.0);
        let divider = look.lit(DIVIDER_RGB, 1.0);
        let white = look.lit(LANDMARK_RGB, 1.0);
        let to_u8 = |c: [f32; 3]| [clamp_u8(c[0]), clamp_u8(c[1]), clamp_u8(c[2])];
        let (road8, curb8, terrain8) = (
            to_u8(road),
            to_u8(look.lit(CURB_RGB, 1.0)),
            to_u8(look.lit(TERRAIN_RGB, 1.0)),
        );
        let tex_amp = look.road_texture;
        let half_w = DECK_HALF_WIDTH as f32;
        let outer = (DECK_HALF_WIDTH + CURB_WIDTH) as f32;
        let (xmin, xmax) = (ROAD_X_MIN as f32, ROAD_X_MAX as f32);
        let (lm_hx, lm_hy) = (
            (LANDMARK_LENGTH / 2.0) as f32,
            (LANDMARK_WIDTH / 2.0) as f32,
        );
        let (lm_y, lm_x0, lm_dx) = (
            LANDMARK_Y as f32,
            LANDMARK_X0 as f32,
            LANDMARK_SPACING as f32,
        );
        let lm_last = (LANDMARK_COUNT_PER_ROW - 1) as f32;
        let (div_in, div_out) = (DIVIDER_INNER as f32, DIVIDER_OUTER as f32);
        let terrain_drop = (c.z - TERRAIN_Z) as f32;
        let mut g = std::mem::take(&mut self.row_scratch);
        g.resize(w);
        let tex = &self.texture;
        let img = &mut self.image;
        let img_rows = img
            .rgb
            .chunks_exact_mut(w * 3)
            .zip(img.depth.chunks_exact_mut(w))
            .zip(img.id.chunks_exact_mut(w));
        for (j, ((rgb_row, depth_row), id_row)) in img_rows
            .enumerate()
            .take(h)
            .skip(rows.start)
            .take(rows.len())
        {
            let row0 = r.mul_vec(v3(-k.cx / k.fx, (j as f64 - k.cy) / k.fy, 1.0));
            let (ax, ay, az) = (row0.x as f32, row0.y as f32, row0.z as f32);
            g.compute(ax, ay, az, [dux, duy, duz], [dvx, dvy, dvz], [cx, cy, cz]);
            // Texture at every other pixel, interpolated between: the grain
            // spans several pixels wherever it is drawn at all.
            if tex_amp > 0.0 {
                for i in (0..w).step_by(2) {
                    let fade = 1.0 - g.hx[i].max(g.hy[i]) * (0.5 / TEX_CELL);
                    g.tex[i] = if fade > 0.0 && g.q[i] < 0.0 && g.y[i].abs() <= half_w {
                        sample_texture(tex, g.x[i], g.y[i]) * tex_amp * fade.min(1.0)
                    } else {
                        0.0
                    };
                }
                for i in (1..w).step_by(2) {
                    let next = if i + 1 < w {
                        g.tex[i + 1]
                    } else {
                        g.tex[i - 1]
                    };
                    g.tex[i] = 0.5 * (g.tex[i - 1] + next);
                }
            }
            let pixels = rgb_row
                .chunks_exact_mut(3)
                .zip(depth_row.iter_mut())
                .zip(id_row.iter_mut());
            for (i, ((px, depth_px), id_px)) in pixels.enumerate() {
                let (q, t, x, y) = (g.q[i], g.t[i], g.x[i], g.y[i]);
                if q >= -1e-6 {
                    // Sky (the ray does not go down): a gradient with elevation.
                    let fi = i as f32;
                    let (dx, dy, dz) = (ax + fi * dux, ay + fi * duy, az + fi * duz);
                    let e = (dz / (dx * dx + dy * dy + dz * dz).sqrt()).clamp(0.0, 1.0);
                    px.copy_from_slice(&to_u8([
                        190.0 - 80.0 * e,
                        205.0 - 55.0 * e,
                        225.0 - 15.0 * e,
                    ]));
                    *depth_px = f32::INFINITY;
                    *id_px = ID_SKY;
                    continue;
                }
                let ya = y.abs();
                if !(ya <= outer && x >= xmin && x <= xmax) {
                    px.copy_from_slice(&terrain8);
                    *depth_px = terrain_drop * -q;
                    *id_px = ID_TERRAIN;
                    continue;
                }
                *depth_px = t;
                if ya > half_w {
                    // Under the curb: always hidden by the curb's faces.
                    px.copy_from_slice(&curb8);
                    *id_px = ID_CURB;
                    continue;
                }
                *id_px = ID_ROAD;
                let (hx, hy) = (g.hx[i], g.hy[i]);
                // Coverage of the markings: the box estimate over the
                // footprint's bounding box decides inside / outside; pixels
                // it calls partial are integrated over the true footprint.
                let foot = [x, y, g.xu[i], g.yu[i], g.xv[i], g.yv[i]];
                let mut c_div = 0.0;
                if ya < div_out + hy {
                    for (a0, a1) in [(div_in, div_out), (-div_out, -div_in)] {
                        let c = cover(a0, a1, y, hy);
                        c_div += if c > 0.0 && c < 1.0 {
                            footprint_cover(&foot, f32::NEG_INFINITY, f32::INFINITY, a0, a1)
                        } else {
                            c
                        };
                    }
                }
                let mut c_lm = 0.0;
                if (ya - lm_y).abs() < lm_hy + hy {
                    let kx = (floor_i((x - lm_x0) / lm_dx + 0.5) as f32).clamp(0.0, lm_last);
                    let xc = lm_x0 + kx * lm_dx;
                    let yc = if y > 0.0 { lm_y } else { -lm_y };
                    let (x0, x1, y0, y1) = (xc - lm_hx, xc + lm_hx, yc - lm_hy, yc + lm_hy);
                    c_lm = cover(x0, x1, x, hx) * cover(y0, y1, y, hy);
                    if c_lm > 0.0 && c_lm < 1.0 {
                        c_lm = footprint_cover(&foot, x0, x1, y0, y1);
                    }
                }
                let grey = if tex_amp > 0.0 { g.tex[i] } else { 0.0 };
                if c_div == 0.0 && c_lm == 0.0 {
                    if grey == 0.0 {
                        px.copy_from_slice(&road8);
                    } else {
                        px.copy_from_slice(&to_u8([
                            road[0] + grey,
                            road[1] + grey,
                            road[2] + grey,
                        ]));
                    }
                } else {
                    let c_road = (1.0 - c_div - c_lm).max(0.0);
                    let mix = |ch: usize| {
                        (road[ch] + grey) * c_road + divider[ch] * c_div + white[ch] * c_lm
                    };
                    px.copy_from_slice(&to_u8([mix(0), mix(1), mix(2)]));
                }
            }
        }
        self.row_scratch = g;
    }

    #[inline(never)]
    fn shadows(&mut self, pose: &CameraPose, look: &Look, rows: std::ops::Range<usize>) {
        let w = self.image.width;
        let pixels = rows.start * w..rows.end * w;
        self.image.shadow[pixels.clone()].fill(0);
        let l = look.sun_dir();
        if l.z <= 0.05 {
            return;
        }
        self.mask[pixels.clone()].fill(0);
        mesh::shadow_casters(&mut self.casters, &self.tris);
        let casters = std::mem::take(&mut self.casters);
        let mut pts2 = Vec::new();
        for caster in &casters {
            pts2.clear();
            pts2.extend(caster.iter().map(|&p| along_sun(l, p)));
            if !self.may_reach(pose, &pts2, &rows) {
                continue;
            }
            let hull = convex_hull(&mut pts2);
            if hull.len() < 3 {
                continue;
            }
            let poly: Vec<Vec3> = hull
                .iter()
                .map(|q| pose.to_cam(v3(q[0], q[1], 0.0)))
                .collect();
            let clipped = clip_near(&poly);
            let screen: Vec<[f64; 3]> = clipped.iter().map(|p| self.to_screen(*p)).collect();
            for k in 1..screen.len().saturating_sub(1) {
                let tri = [screen[0], screen[k], screen[k + 1]];
                raster(&tri, self.image.width, &rows, |p, _| {
                    self.mask[p] = 1;
                });
            }
        }
        self.casters = casters;
        let f = (look.shadow_factor() * 256.0) as u32;
        for (p, &m) in self
            .mask
            .iter()
            .enumerate()
            .skip(pixels.start)
            .take(pixels.len())
        {
            if m != 0 && self.image.id[p] == ID_ROAD {
                self.image.shadow[p] = 1;
                for c in &mut self.image.rgb[p * 3..p * 3 + 3] {
                    *c = ((u32::from(*c) * f) >> 8) as u8;
                }
            }
        }
    }

    /// Whether deck points `pts` (their bounding box) may cover image rows
    /// `rows`: false only when the box is wholly in front of the camera and
    /// its image lies above or below them (a shadow band of a rolling
    /// shutter need not hull a caster whose shadow falls elsewhere).
    fn may_reach(
        &self,
        pose: &CameraPose,
        pts: &[[f64; 2]],
        rows: &std::ops::Range<usize>,
    ) -> bool {
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for p in pts {
            x0 = x0.min(p[0]);
            x1 = x1.max(p[0]);
            y0 = y0.min(p[1]);
            y1 = y1.max(p[1]);
        }
        let (mut v0, mut v1) = (f64::INFINITY, f64::NEG_INFINITY);
        for (x, y) in [(x0, y0), (x0, y1), (x1, y0), (x1, y1)] {
            let c = pose.to_cam(v3(x, y, 0.0));
            if c.z.is_nan() || c.z < ZNEAR {
                return true;
            }
            let v = self.to_screen(c)[1];
            v0 = v0.min(v);
            v1 = v1.max(v);
        }
        v1 >= rows.start as f64 - 1.0 && v0 <= rows.end as f64
    }

    fn to_screen(&self, p: Vec3) -> [f64; 3] {
        let k = &self.model.intrinsics;
        [k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy, 1.0 / p.z]
    }

    #[inline(never)]
    fn raster_tri(
        &mut self,
        pose: &CameraPose,
        t: &Tri,
        rgb: [u8; 3],
        rows: &std::ops::Range<usize>,
    ) {
        // Back-face culling: the camera must be on the outer side.
        if t.normal.dot(t.p[0] - pose.position) >= 0.0 {
            return;
        }
        let cam = t.p.map(|p| pose.to_cam(p));
        if cam.iter().all(|p| p.z < ZNEAR) {
            return;
        }
        let clipped = clip_near(&cam);
        let screen: Vec<[f64; 3]> = clipped.iter().map(|p| self.to_screen(*p)).collect();
        let w = self.image.width;
        let img = &mut self.image;
        for k in 1..screen.len().saturating_sub(1) {
            let tri = [screen[0], screen[k], screen[k + 1]];
            raster(&tri, w, rows, |p, inv_z| {
                let z = (1.0 / inv_z) as f32;
                if z < img.depth[p] {
                    img.depth[p] = z;
                    img.id[p] = t.id;
                    img.rgb[p * 3..p * 3 + 3].copy_from_slice(&rgb);
                }
            });
        }
    }

    fn distort(&mut self) {
        let Some(map) = &self.remap else { return };
        let (w, h) = (self.image.width, self.image.height);
        let src_rgb = self.image.rgb.clone();
        let src_depth = self.image.depth.clone();
        let src_id = self.image.id.clone();
        let src_shadow = self.image.shadow.clone();
        for (p, &(su, sv)) in map.iter().enumerate() {
            let (u0, v0) = (su.floor(), sv.floor());
            let (fu, fv) = (su - u0, sv - v0);
            let at = |du: f32, dv: f32| {
                let uu = (u0 + du).clamp(0.0, (w - 1) as f32) as usize;
                let vv = (v0 + dv).clamp(0.0, (h - 1) as f32) as usize;
                vv * w + uu
            };
            let (a, b, c, d) = (at(0.0, 0.0), at(1.0, 0.0), at(0.0, 1.0), at(1.0, 1.0));
            for ch in 0..3 {
                let s = |q: usize| f32::from(src_rgb[q * 3 + ch]);
                let val = (s(a) * (1.0 - fu) + s(b) * fu) * (1.0 - fv)
                    + (s(c) * (1.0 - fu) + s(d) * fu) * fv;
                self.image.rgb[p * 3 + ch] = clamp_u8(val);
            }
            let nearest = at(fu.round(), fv.round());
            self.image.depth[p] = src_depth[nearest];
            self.image.id[p] = src_id[nearest];
            self.image.shadow[p] = src_shadow[nearest];
        }
    }

    fn blur(&mut self, radius: f32) {
        // Separable [a, 1 − 2a, a] passes; a grows with the radius, and
        // radii over one pixel repeat the pass.
        let (w, h) = (self.image.width, self.image.height);
        let passes = radius.ceil().max(1.0) as usize;
        let a = (radius / passes as f32).clamp(0.0, 1.0) / 3.0;
        self.scratch.resize(self.image.rgb.len(), 0);
        for _ in 0..passes {
            for (stride, len, lines, step) in [(3, w, h, w * 3), (w * 3, h, w, 3)] {
                let src = &self.image.rgb;
                let dst = &mut self.scratch;
                for line in 0..lines {
                    for ch in 0..3 {
                        let base = line * step + ch;
                        for x in 0..len {
                            let at = |xx: usize| f32::from(src[base + xx * stride]);
                            let l = at(x.saturating_sub(1));
                            let r = at((x + 1).min(len - 1));
                            dst[base + x * stride] =
                                clamp_u8(a * (l + r) + (1.0 - 2.0 * a) * at(x));
                        }
                    }
                }
                std::mem::swap(&mut self.image.rgb, &mut self.scratch);
            }
        }
    }

    #[inline(never)]
    fn sensor_noise(&mut self, sigma: f32, seed: u64) {
        if sigma <= 0.0 {
            return;
        }
        let mut rng = Rng::new("sensor-noise", seed, 0);
        // Chunks of the image take consecutive table entries from random
        // offsets: cheap, and uncorrelated at any scale that matters here.
        if self.noise_scaled.0 != sigma {
            self.noise_scaled = (
                sigma,
                self.noise
                    .iter()
                    .map(|z| (sigma * z).round() as i16)
                    .collect(),
            );
        }
        let table = &self.noise_scaled.1;
        let mask = NOISE_TABLE - 1;
        for chunk in self.image.rgb.chunks_mut(1024) {
            let offset = rng.below(NOISE_TABLE as u64) as usize;
            for (n, c) in chunk.iter_mut().enumerate() {
                let z = table[(offset + n) & mask];
                *c = (i16::from(*c) + z).clamp(0, 255) as u8;
            }
        }
    }
}

/// Where point `p`'s shadow falls on the road plane (Z = 0) with the sun
/// in direction `l`.
fn along_sun(l: Vec3, p: Vec3) -> [f64; 2] {
    let s = p.z / l.z;
    [p.x - s * l.x, p.y - s * l.y]
}

/// Clips a convex polygon in camera coordinates to `z ≥ ZNEAR`.
fn clip_near(poly: &[Vec3]) -> Vec<Vec3> {
    let mut out = Vec::with_capacity(poly.len() + 2);
    for i in 0..poly.len() {
        let a = poly[i];
        let b = poly[(i + 1) % poly.len()];
        let (ina, inb) = (a.z >= ZNEAR, b.z >= ZNEAR);
        if ina {
            out.push(a);
        }
        if ina != inb {
            let s = (ZNEAR - a.z) / (b.z - a.z);
            out.push(a + (b - a) * s);
        }
    }
    out
}

/// Calls `f(pixel_index, inv_z)` for every pixel centre of image rows
/// `rows` (of an image `w` wide) inside a screen triangle `[u, v, 1/z]`,
/// with 1/z interpolated (it is affine on screen).
fn raster(
    tri: &[[f64; 3]; 3],
    w: usize,
    rows: &std::ops::Range<usize>,
    mut f: impl FnMut(usize, f64),
) {
    let [a, b, c] = *tri;
    let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
    if area.abs() < 1e-12 || !area.is_finite() {
        return;
    }
    let umin = a[0].min(b[0]).min(c[0]).ceil().max(0.0);
    let umax = a[0].max(b[0]).max(c[0]).floor().min(w as f64 - 1.0);
    let vmin = a[1].min(b[1]).min(c[1]).ceil().max(rows.start as f64);
    let vmax = a[1].max(b[1]).max(c[1]).floor().min(rows.end as f64 - 1.0);
    if umin > umax || vmin > vmax {
        return;
    }
    let inv = 1.0 / area;
    // Barycentric weights as affine functions of (u, v).
    let edge = |p: [f64; 3], q: [f64; 3]| {
        let du = (p[1] - q[1]) * inv;
        let dv = (q[0] - p[0]) * inv;
        let c0 = (p[0] * q[1] - p[1] * q[0]) * inv;
        (du, dv, c0)
    };
    let (w0u, w0v, w0c) = edge(b, c);
    let (w1u, w1v, w1c) = edge(c, a);
    let (w2u, w2v, w2c) = edge(a, b);
    for vv in vmin as usize..=vmax as usize {
        let fv = vv as f64;
        // Each weight is affine in u along the row: intersect the three
        // half-lines where it is non-negative, so only covered pixels are
        // visited (curb faces span the whole image).
        let mut lo = umin;
        let mut hi = umax;
        for (wu, wv, wc) in [(w0u, w0v, w0c), (w1u, w1v, w1c), (w2u, w2v, w2c)] {
            let c = wc + wv * fv;
            if wu.abs() < 1e-15 {
                if c < 0.0 {
                    hi = lo - 1.0;
                }
            } else if wu > 0.0 {
                lo = lo.max((-c / wu).ceil());
            } else {
                hi = hi.min((-c / wu).floor());
            }
        }
        if lo > hi {
            continue;
        }
        let row = vv * w;
        for uu in lo as usize..=hi as usize {
            let fu = uu as f64;
            let l0 = (w0c + w0v * fv + w0u * fu).max(0.0);
            let l1 = (w1c + w1v * fv + w1u * fu).max(0.0);
            let l2 = (w2c + w2v * fv + w2u * fu).max(0.0);
            f(row + uu, l0 * a[2] + l1 * b[2] + l2 * c[2]);
        }
    }
}

/// A seeded, tileable asphalt texture in `[-1, 1]`: two octaves of smoothed
/// value noise on a 256² grid of 4 cm cells (a 10.24 m tile).
fn road_texture(seed: u64) -> Vec<f32> {
    let mut rng = Rng::new("road-texture", seed, 0);
    let n = TEX_SIZE;
    let white: Vec<f32> = (0..n * n).map(|_| rng.range(-1.0, 1.0) as f32).collect();
    let coarse: Vec<f32> = (0..(n / 8) * (n / 8))
        .map(|_| rng.range(-1.0, 1.0) as f32)
        .collect();
    let mut out = vec![0.0; n * n];
    for y in 0..n {
        for x in 0..n {
            // 3×3 smoothing of the fine octave, bilinear coarse octave.
            let mut s = 0.0;
            for dy in [n - 1, 0, 1] {
                for dx in [n - 1, 0, 1] {
                    s += white[((y + dy) % n) * n + (x + dx) % n];
                }
            }
            let (cx, cy) = (x as f32 / 8.0, y as f32 / 8.0);
            let (x0, y0) = (cx.floor() as usize, cy.floor() as usize);
            let (fx, fy) = (cx.fract(), cy.fract());
            let m = n / 8;
            let g = |xx: usize, yy: usize| coarse[(yy % m) * m + xx % m];
            let c = (g(x0, y0) * (1.0 - fx) + g(x0 + 1, y0) * fx) * (1.0 - fy)
                + (g(x0, y0 + 1) * (1.0 - fx) + g(x0 + 1, y0 + 1) * fx) * fy;
            out[y * n + x] = (0.6 * s / 3.0 + 0.4 * c).clamp(-1.0, 1.0);
        }
    }
    out
}

#[inline]
fn sample_texture(tex: &[f32], x: f32, y: f32) -> f32 {
    const INV_CELL: f32 = 1.0 / TEX_CELL;
    let (u, v) = (x * INV_CELL, y * INV_CELL);
    let (iu, iv) = (floor_i(u), floor_i(v));
    let (fu, fv) = (u - iu as f32, v - iv as f32);
    let m = TEX_SIZE - 1;
    let (u0, v0) = (iu as usize & m, iv as usize & m);
    let (u1, v1) = ((u0 + 1) & m, (v0 + 1) & m);
    let (r0, r1) = (v0 * TEX_SIZE, v1 * TEX_SIZE);
    let top = tex[r0 + u0] + (tex[r0 + u1] - tex[r0 + u0]) * fu;
    let bottom = tex[r1 + u0] + (tex[r1 + u1] - tex[r1 + u0]) * fu;
    top + (bottom - top) * fv
}

/// For every pixel of a distorted image, the pixel of the ideal (pinhole)
/// image it shows: undistort by fixed-point iteration (as OpenCV's
/// undistortPoints) and re-project.
fn distortion_map(model: &CameraModel) -> Vec<(f32, f32)> {
    let k = model.intrinsics;
    let d = model.distortion;
    let (w, h) = (model.width as usize, model.height as usize);
    let mut out = Vec::with_capacity(w * h);
    for v in 0..h {
        for u in 0..w {
            let xd = (u as f64 - k.cx) / k.fx;
            let yd = (v as f64 - k.cy) / k.fy;
            let (mut x, mut y) = (xd, yd);
            for _ in 0..20 {
                let (dx, dy) = d.distort(x, y);
                x -= dx - xd;
                y -= dy - yd;
            }
            out.push(((x * k.fx + k.cx) as f32, (y * k.fy + k.cy) as f32));
        }
    }
    out
}
