//! Semi-global block matching, as OpenCV's `StereoSGBM` computes it in its default mode
//! (`MODE_SGBM`): the steps and their integer arithmetic follow OpenCV's documented behaviour, so
//! the output can be compared with OpenCV's pixel for pixel.
//!
//! For every left pixel `x` and disparity `d` (the right pixel `x - d`):
//! 1. **Pixel cost** (Birchfield and Tomasi, "A pixel dissimilarity measure that is insensitive to
//!    image sampling", PAMI 1998), on two channels: the horizontal Sobel derivative clipped to
//!    `[-cap, cap]` and shifted by `cap`, and the intensity; each pixel's value is compared with
//!    the interval spanned by its neighbour's half-pixel interpolations, and the intensity term is
//!    divided by 4.
//! 2. **Block sum** over `block_size x block_size` pixels (borders replicated).
//! 3. **Aggregation** along five paths (left to right, the three from the row above, right to left;
//!    Hirschmuller, "Stereo processing by semiglobal matching and mutual information", PAMI 2008):
//!    `L(p, d) = C(p, d) + min(L(p-r, d), L(p-r, d +- 1) + P1, min_k L(p-r, k) + P2) - min_k L(p-r, k)`,
//!    summed into `S(p, d)` (saturating at `i16::MAX`).
//! 4. **Winner take all** with the uniqueness margin (no other disparity, more than one away, within
//!    `uniqueness_ratio` percent of the best), a parabola through the best cost and its neighbours
//!    for 1/16 px, and the **left-right check** against the right image's own winners.
//! 5. A **3x3 median** and the **speckle filter** (connected regions of at most
//!    `speckle_window_size` pixels whose neighbours differ by at most `speckle_range` are removed).

use super::image::GrayImage;
use super::post::{filter_speckles, median3};
use super::StereoError;
use serde::{Deserialize, Serialize};

/// Disparities are in 1/16 px, as OpenCV's matchers report them.
pub const DISP_SCALE: i32 = 16;
const DISP_SHIFT: i32 = 4;
const MAX_COST: i16 = i16::MAX;

/// The matcher's settings, named and defaulted as `cv2.StereoSGBM_create` takes them. Defaults: the
/// settings of the stereo head this project measured against OpenCV (a 9 px block, OpenCV's
/// recommended `P1 = 8 x block^2` and `P2 = 32 x block^2` for one channel, its sample's
/// `preFilterCap` 63, uniqueness 10 %, speckle window 100 px of range 2, the left-right check at 1
/// px), searching 64 disparities from 0.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SgbmParams {
    /// The smallest disparity searched, px.
    pub min_disparity: i32,
    /// How many disparities are searched (a positive multiple of 16).
    pub num_disparities: i32,
    /// The matched block's side, px (odd).
    pub block_size: i32,
    /// The penalty for a disparity change of one pixel between neighbours.
    pub p1: i32,
    /// The penalty for a larger change (at least `p1 + 1`).
    pub p2: i32,
    /// The largest allowed difference between the left and the right image's disparities, px
    /// (OpenCV: 0 or less means 1).
    pub disp12_max_diff: i32,
    /// The derivative's clipping value (OpenCV: at least 15, made odd).
    pub pre_filter_cap: i32,
    /// The margin, percent, by which the best cost must beat every other disparity more than one
    /// away.
    pub uniqueness_ratio: i32,
    /// The largest connected region removed as a speckle, px (0: no speckle filter).
    pub speckle_window_size: i32,
    /// The largest disparity difference, px, inside a connected region.
    pub speckle_range: i32,
}

impl Default for SgbmParams {
    fn default() -> Self {
        SgbmParams {
            min_disparity: 0,
            num_disparities: 64,
            block_size: 9,
            p1: 8 * 81,
            p2: 32 * 81,
            disp12_max_diff: 1,
            pre_filter_cap: 63,
            uniqueness_ratio: 10,
            speckle_window_size: 100,
            speckle_range: 2,
        }
    }
}

/// The values OpenCV actually uses (its substitutions for zero or out-of-range settings).
struct Effective {
    min_d: i32,
    max_d: i32,
    half: usize,
    ftzero: i16,
    p1: i16,
    p2: i16,
    uniqueness: i32,
    disp12: i32,
}

impl SgbmParams {
    /// Checks every value; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        if self.num_disparities <= 0 || self.num_disparities % 16 != 0 {
            return Err(format!(
                "num_disparities = {}: must be a positive multiple of 16",
                self.num_disparities
            ));
        }
        if self.block_size < 1 || self.block_size % 2 == 0 {
            return Err(format!(
                "block_size = {}: must be odd and at least 1",
                self.block_size
            ));
        }
        if !(0..100).contains(&self.uniqueness_ratio) {
            return Err(format!(
                "uniqueness_ratio = {}: must be a percentage in [0, 100)",
                self.uniqueness_ratio
            ));
        }
        if self.p1 < 0 || self.p2 < 0 || self.speckle_window_size < 0 || self.speckle_range < 0 {
            return Err("p1, p2, speckle_window_size and speckle_range must be >= 0".into());
        }
        if self.min_disparity.abs() > 4096 || self.num_disparities > 4096 {
            return Err(format!(
                "disparity range [{}, {}): at most 4096 px",
                self.min_disparity,
                self.min_disparity + self.num_disparities
            ));
        }
        // The block's cost sum and P2 must fit the 16-bit costs OpenCV uses.
        let e = self.effective();
        let per_pixel = 2 * e.ftzero as i64 + 255 / 4;
        let block = (2 * e.half as i64 + 1).pow(2);
        if per_pixel * block + e.p2 as i64 > i16::MAX as i64 {
            return Err(format!(
                "block_size = {} with pre_filter_cap = {} and p2 = {}: the block's cost overflows \
                 the matcher's 16-bit costs (as it would in OpenCV); use a smaller block or cap",
                self.block_size, self.pre_filter_cap, self.p2
            ));
        }
        Ok(())
    }

    fn effective(&self) -> Effective {
        let block = if self.block_size > 0 {
            self.block_size
        } else {
            5
        };
        let p1 = if self.p1 > 0 { self.p1 } else { 2 };
        let p2 = (if self.p2 > 0 { self.p2 } else { 5 }).max(p1 + 1);
        Effective {
            min_d: self.min_disparity,
            max_d: self.min_disparity + self.num_disparities,
            half: (block / 2) as usize,
            ftzero: (self.pre_filter_cap.max(15) | 1).min(1023) as i16,
            p1: p1.min(i16::MAX as i32) as i16,
            p2: p2.min(i16::MAX as i32) as i16,
            uniqueness: if self.uniqueness_ratio >= 0 {
                self.uniqueness_ratio
            } else {
                10
            },
            disp12: if self.disp12_max_diff > 0 {
                self.disp12_max_diff
            } else {
                1
            },
        }
    }
}

/// A disparity map in 1/16 px ([`DISP_SCALE`]), row-major, `invalid` (`(min_disparity - 1) x 16`)
/// where the matcher found none: what `StereoSGBM::compute` returns.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Disparity {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Disparities, 1/16 px.
    pub data: Vec<i16>,
    /// The value that marks no disparity.
    pub invalid: i16,
}

impl Disparity {
    /// The disparity at `(x, y)` in pixels, if there is one.
    pub fn get_px(&self, x: usize, y: usize) -> Option<f64> {
        let d = *self.data.get(y * self.width + x)?;
        (x < self.width && d != self.invalid).then(|| d as f64 / DISP_SCALE as f64)
    }

    /// Pixels with a disparity.
    pub fn valid_count(&self) -> usize {
        self.data.iter().filter(|&&d| d != self.invalid).count()
    }
}

fn check_pair(left: &GrayImage, right: &GrayImage) -> Result<(), StereoError> {
    left.check()
        .map_err(|m| StereoError::Size(format!("left image: {m}")))?;
    right
        .check()
        .map_err(|m| StereoError::Size(format!("right image: {m}")))?;
    if left.width != right.width || left.height != right.height {
        return Err(StereoError::Size(format!(
            "the left image is {}x{} and the right {}x{}: a rectified pair has one size",
            left.width, left.height, right.width, right.height
        )));
    }
    Ok(())
}

/// The disparity map of a rectified pair, as `cv2.StereoSGBM_create(...).compute(left, right)`
/// returns it: the matcher's winners ([`raw_disparity`]), a 3x3 median and the speckle filter.
pub fn sgbm(
    left: &GrayImage,
    right: &GrayImage,
    params: &SgbmParams,
) -> Result<Disparity, StereoError> {
    let mut d = raw_disparity(left, right, params)?;
    median3(&mut d);
    if params.speckle_window_size > 0 {
        filter_speckles(
            &mut d,
            params.speckle_window_size as usize,
            DISP_SCALE * params.speckle_range,
        );
    }
    Ok(d)
}

/// Per-row buffers of the pixel cost.
struct CostRow {
    /// Left: clipped derivative and intensity, by column.
    left: [Vec<i16>; 2],
    /// Right, reversed (index `w - 1 - x`): the value, and the minimum and maximum over its
    /// half-pixel neighbourhood.
    right: [Vec<i16>; 2],
    right_lo: [Vec<i16>; 2],
    right_hi: [Vec<i16>; 2],
}

/// The clipped, shifted horizontal Sobel derivative of row `y` (borders: the shift alone).
#[inline(always)]
fn derivative(img: &GrayImage, y: usize, ftzero: i16, out: &mut [i16]) {
    let w = img.width;
    let h = img.height;
    let row = img.row(y);
    let up = img.row(if y > 0 { y - 1 } else { y });
    let down = img.row(if y + 1 < h { y + 1 } else { y });
    let cap = ftzero as i32;
    out[0] = ftzero;
    if w > 1 {
        out[w - 1] = ftzero;
    }
    for x in 1..w.saturating_sub(1) {
        let g = (row[x + 1] as i32 - row[x - 1] as i32) * 2 + up[x + 1] as i32 - up[x - 1] as i32
            + down[x + 1] as i32
            - down[x - 1] as i32;
        out[x] = (g.clamp(-cap, cap) + cap) as i16;
    }
}

impl CostRow {
    fn new(w: usize) -> CostRow {
        CostRow {
            left: [vec![0; w], vec![0; w]],
            right: [vec![0; w], vec![0; w]],
            right_lo: [vec![0; w], vec![0; w]],
            right_hi: [vec![0; w], vec![0; w]],
        }
    }

    /// The Birchfield-Tomasi cost of row `y`, `cost[(x - min_x1) * D + (d - min_d)]` for the
    /// columns `[min_x1, max_x1)`.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn compute(
        &mut self,
        left: &GrayImage,
        right: &GrayImage,
        y: usize,
        e: &Effective,
        min_x1: usize,
        max_x1: usize,
        cost: &mut [i16],
    ) {
        let w = left.width;
        let dn = (e.max_d - e.min_d) as usize;
        derivative(left, y, e.ftzero, &mut self.left[0]);
        let mut rd = std::mem::take(&mut self.right[0]);
        derivative(right, y, e.ftzero, &mut self.right_lo[0]);
        for x in 0..w {
            rd[w - 1 - x] = self.right_lo[0][x];
        }
        self.right[0] = rd;
        // The intensity channel (the borders carry the derivative's shift, as in OpenCV).
        let (lrow, rrow) = (left.row(y), right.row(y));
        for x in 0..w {
            let border = x == 0 || x + 1 == w;
            self.left[1][x] = if border { e.ftzero } else { lrow[x] as i16 };
            self.right[1][w - 1 - x] = if border { e.ftzero } else { rrow[x] as i16 };
        }
        // Each channel's right-image interval (the minimum and maximum over each pixel's
        // half-pixel neighbourhood), then both channels' costs in one pass over the row's costs.
        for c in 0..2 {
            let p2 = &self.right[c];
            let (lo, hi) = (&mut self.right_lo[c], &mut self.right_hi[c]);
            for x in 0..w {
                let v = p2[x];
                let vl = if x > 0 { (v + p2[x - 1]) / 2 } else { v };
                let vr = if x + 1 < w { (v + p2[x + 1]) / 2 } else { v };
                lo[x] = vl.min(vr).min(v);
                hi[x] = vl.max(vr).max(v);
            }
        }
        // A left pixel's value and its interval.
        let interval = |p1: &[i16], x: usize| {
            let u = p1[x];
            let ul = if x > 0 { (u + p1[x - 1]) / 2 } else { u };
            let ur = if x + 1 < w { (u + p1[x + 1]) / 2 } else { u };
            (u, ul.min(ur).min(u), ul.max(ur).max(u))
        };
        for x in min_x1..max_x1 {
            let (ua, ua0, ua1) = interval(&self.left[0], x);
            let (ub, ub0, ub1) = interval(&self.left[1], x);
            // Right pixel x - d sits at reversed index w - 1 - x + d.
            let base = (w as i32 - 1 - x as i32 + e.min_d) as usize;
            let r = base..base + dn;
            let (va, va0, va1) = (
                &self.right[0][r.clone()],
                &self.right_lo[0][r.clone()],
                &self.right_hi[0][r.clone()],
            );
            let (vb, vb0, vb1) = (
                &self.right[1][r.clone()],
                &self.right_lo[1][r.clone()],
                &self.right_hi[1][r],
            );
            let out = &mut cost[(x - min_x1) * dn..(x - min_x1 + 1) * dn];
            for i in 0..dn {
                // The derivative's term in full, the intensity's divided by 4.
                let ca = (ua - va1[i])
                    .max(va0[i] - ua)
                    .max(0)
                    .min((va[i] - ua1).max(ua0 - va[i]).max(0));
                let cb = (ub - vb1[i])
                    .max(vb0[i] - ub)
                    .max(0)
                    .min((vb[i] - ub1).max(ub0 - vb[i]).max(0));
                out[i] = ca + (cb >> 2);
            }
        }
    }
}

/// One step of a path: `out[d] = c[d] + min(prev[d], prev[d +- 1] + p1, delta) - delta` over the
/// interior of `prev` (`prev[0]` and `prev[D + 1]` hold `MAX_COST`).
#[inline(always)]
fn path_cost(c: i16, lo: i16, mid: i16, hi: i16, delta: i16, p1: i16) -> i16 {
    let v = mid
        .min(lo.saturating_add(p1))
        .min(hi.saturating_add(p1))
        .min(delta);
    c.wrapping_add(v.wrapping_sub(delta))
}

/// The four forward paths at one pixel (left to right, and from the row above: up-left, up,
/// up-right), fused: each path's costs into `out[k]`, their saturating sum into `s`; returns each
/// path's minimum.
#[inline(always)]
fn forward4(
    c: &[i16],
    prev: [&[i16]; 4],
    delta: [i16; 4],
    p1: i16,
    out: [&mut [i16]; 4],
    s: &mut [i16],
) -> [i16; 4] {
    let n = c.len();
    let [a, b, cc, d] = prev;
    let (a, b, cc, d) = (&a[..n + 2], &b[..n + 2], &cc[..n + 2], &d[..n + 2]);
    let [o0, o1, o2, o3] = out;
    let (o0, o1, o2, o3, s) = (
        &mut o0[..n],
        &mut o1[..n],
        &mut o2[..n],
        &mut o3[..n],
        &mut s[..n],
    );
    let mut m = [MAX_COST; 4];
    for i in 0..n {
        let ci = c[i];
        let l0 = path_cost(ci, a[i], a[i + 1], a[i + 2], delta[0], p1);
        let l1 = path_cost(ci, b[i], b[i + 1], b[i + 2], delta[1], p1);
        let l2 = path_cost(ci, cc[i], cc[i + 1], cc[i + 2], delta[2], p1);
        let l3 = path_cost(ci, d[i], d[i + 1], d[i + 2], delta[3], p1);
        o0[i] = l0;
        o1[i] = l1;
        o2[i] = l2;
        o3[i] = l3;
        m[0] = m[0].min(l0);
        m[1] = m[1].min(l1);
        m[2] = m[2].min(l2);
        m[3] = m[3].min(l3);
        s[i] = l0.saturating_add(l1).saturating_add(l2).saturating_add(l3);
    }
    m
}

/// Where a path slot's costs start: 16 values into the slot, so that with slots of a multiple of
/// 16 values in a buffer that starts on a 32-byte boundary ([`Aligned`]) every 16-cost chunk of
/// them is one whole AVX2 vector, within one cache line. The slot's first border (`MAX_COST`) sits
/// just before them; its second is the next slot's first value (`MAX_COST` too, never written).
const LEAD: usize = 16;

/// Slot `i` of a row of path costs, from its first border: the border, D costs, the border.
#[inline(always)]
fn slot_of(v: &[i16], i: usize, stride: usize, dn: usize) -> &[i16] {
    &v[i * stride + LEAD - 1..i * stride + LEAD + dn + 1]
}

/// Where slot `i`'s D costs lie in a row of path costs.
#[inline(always)]
fn costs_of(i: usize, stride: usize, dn: usize) -> std::ops::Range<usize> {
    i * stride + LEAD..i * stride + LEAD + dn
}

/// A row of `slots` path slots of `stride` values (see [`LEAD`]): zero costs between borders.
fn path_row(slots: usize, stride: usize) -> Aligned {
    let mut v = Aligned::new(slots * stride + LEAD, 0);
    for s in v.chunks_mut(stride) {
        s[..LEAD].fill(MAX_COST);
    }
    v
}

/// A buffer of `n` values `fill` whose first lies on a 32-byte boundary (safe code: the vector
/// is over-allocated by one AVX2 vector and the slice starts where the boundary falls).
struct Aligned {
    v: Vec<i16>,
    off: usize,
    n: usize,
}

impl Aligned {
    fn new(n: usize, fill: i16) -> Aligned {
        let v = vec![fill; n + 16];
        let off = v.as_ptr().align_offset(32).min(16);
        Aligned { v, off, n }
    }
}

impl std::ops::Deref for Aligned {
    type Target = [i16];
    fn deref(&self) -> &[i16] {
        &self.v[self.off..self.off + self.n]
    }
}

impl std::ops::DerefMut for Aligned {
    fn deref_mut(&mut self) -> &mut [i16] {
        &mut self.v[self.off..self.off + self.n]
    }
}

/// The right-to-left path at one pixel, added into `s`; returns the path's minimum and the
/// smallest total cost.
#[inline(always)]
fn backward(
    c: &[i16],
    prev: &[i16],
    delta: i16,
    p1: i16,
    out: &mut [i16],
    s: &mut [i16],
) -> (i16, i16) {
    let n = c.len();
    let (prev, out, s) = (&prev[..n + 2], &mut out[..n], &mut s[..n]);
    let (mut m, mut ms) = (MAX_COST, MAX_COST);
    for i in 0..n {
        let l = path_cost(c[i], prev[i], prev[i + 1], prev[i + 2], delta, p1);
        out[i] = l;
        m = m.min(l);
        let t = s[i].saturating_add(l);
        s[i] = t;
        ms = ms.min(t);
    }
    (m, ms)
}

/// The matcher's winners before the median and the speckle filter (OpenCV's
/// `computeDisparitySGBM`). On x86-64 CPUs with AVX2 the same code is compiled for it (sixteen
/// 16-bit lanes instead of eight): integer arithmetic, so the disparities are the same bit for
/// bit either way.
pub fn raw_disparity(
    left: &GrayImage,
    right: &GrayImage,
    params: &SgbmParams,
) -> Result<Disparity, StereoError> {
    check_pair(left, right)?;
    params.validate().map_err(StereoError::Params)?;
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked just above.
        return Ok(unsafe { raw_avx2(left, right, params) });
    }
    Ok(raw_impl(left, right, params))
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn raw_avx2(left: &GrayImage, right: &GrayImage, params: &SgbmParams) -> Disparity {
    raw_impl(left, right, params)
}

/// The horizontal block sums of one row's pixel costs `pix` (`dn` per column) into `slot`, the
/// borders replicated. A function, not a closure, so that it is inlined into each instruction
/// set's entry (a closure does not take on its enclosing function's target features: as one, the
/// cost and these sums ran in 8-lane SSE2 inside the AVX2 entry).
#[inline(always)]
fn horizontal_sums(pix: &[i16], slot: &mut [i16], dn: usize, half: usize) {
    let width1 = slot.len() / dn;
    let last = width1 - 1;
    let at = |x: usize| x.min(last) * dn;
    let (first, rest) = slot.split_at_mut(dn);
    for i in 0..dn {
        let mut s = pix[i] as i32 * (half as i32 + 1);
        for j in 1..=half {
            s += pix[at(j) + i] as i32;
        }
        first[i] = s as i16;
    }
    let mut prev: &[i16] = first;
    for (x, cur) in rest.chunks_exact_mut(dn).enumerate() {
        let x = x + 1;
        let add = &pix[at(x + half)..at(x + half) + dn];
        let from = if x > half { x - half - 1 } else { 0 };
        let sub = &pix[at(from)..at(from) + dn];
        for (((o, &p), &a), &b) in cur.iter_mut().zip(prev).zip(add).zip(sub) {
            *o = p.wrapping_add(a).wrapping_sub(b);
        }
        prev = cur;
    }
}

/// The block sums of the pixel costs: each row's horizontal sums in a ring of 2 half + 2 rows,
/// and their vertical running sum C (plus P2, which saves a subtraction per path).
struct BlockSums {
    /// One row's pixel costs.
    pix: Aligned,
    ring: Aligned,
    cost_row: CostRow,
    nrows: usize,
    width1: usize,
    dn: usize,
    /// The columns matched.
    xs: std::ops::Range<usize>,
}

impl BlockSums {
    /// Row k's pixel costs, then their horizontal sums into its slot of the ring.
    #[inline(always)]
    fn add_row(&mut self, left: &GrayImage, right: &GrayImage, k: usize, e: &Effective) {
        let (nrows, n) = (self.nrows, self.width1 * self.dn);
        self.cost_row
            .compute(left, right, k, e, self.xs.start, self.xs.end, &mut self.pix);
        let slot = &mut self.ring[(k % nrows) * n..(k % nrows + 1) * n];
        horizontal_sums(&self.pix, slot, self.dn, e.half);
    }

    /// C for row 0 (`c` at its start value): the block's first rows added, the top border
    /// replicated. Below row 0, [`BlockSums::next_rows`] and the forward pass update it.
    #[inline(always)]
    fn first_row(&mut self, c: &mut [i16], left: &GrayImage, right: &GrayImage, e: &Effective) {
        let h = left.height;
        let (nrows, n) = (self.nrows, self.width1 * self.dn);
        for k in 0..=e.half {
            if k < h {
                self.add_row(left, right, k, e);
            }
            let src = (k.min(h - 1) % nrows) * n;
            let scale = if k == 0 { e.half as i16 + 1 } else { 1 };
            for (a, &b) in c.iter_mut().zip(&self.ring[src..src + n]) {
                *a = a.wrapping_add(b.wrapping_mul(scale));
            }
        }
    }

    /// Row `y`'s start: on row 0, C in full ([`BlockSums::first_row`], None); below it, the
    /// block's next row into the ring and where the ring holds the rows that C for `y` adds and
    /// subtracts ([`BlockSums::next_rows`]), for the forward pass to update each column just
    /// before its paths read it (one pass over C instead of two).
    #[inline(always)]
    fn start_row(
        &mut self,
        c: &mut [i16],
        left: &GrayImage,
        right: &GrayImage,
        y: usize,
        e: &Effective,
    ) -> Option<(usize, usize)> {
        if y == 0 {
            self.first_row(c, left, right, e);
            None
        } else {
            Some(self.next_rows(left, right, y, e))
        }
    }

    /// Column `x` of C (`cx`) for the row whose [`BlockSums::start_row`] gave `(add, sub)`: C for
    /// the row above plus the entering row's horizontal sums minus the leaving row's.
    #[inline(always)]
    fn update_column(&self, cx: &mut [i16], (add, sub): (usize, usize), x: usize) {
        let (dn, at) = (self.dn, x * self.dn);
        let ra = &self.ring[add + at..add + at + dn];
        let rs = &self.ring[sub + at..sub + at + dn];
        for ((ci, &a), &b) in cx.iter_mut().zip(ra).zip(rs) {
            *ci = ci.wrapping_add(a).wrapping_sub(b);
        }
    }

    /// For row `y > 0`: the block's next row's horizontal sums computed into the ring, and where
    /// the ring holds that row and the one that left the block (C for `y` is C for `y - 1` plus
    /// the first minus the second).
    #[inline(always)]
    fn next_rows(
        &mut self,
        left: &GrayImage,
        right: &GrayImage,
        y: usize,
        e: &Effective,
    ) -> (usize, usize) {
        let h = left.height;
        let (nrows, n) = (self.nrows, self.width1 * self.dn);
        let k = y + e.half;
        if k < h {
            self.add_row(left, right, k, e);
        }
        let add = (k.min(h - 1) % nrows) * n;
        let sub = ((y as i64 - e.half as i64 - 1).max(0) as usize % nrows) * n;
        (add, sub)
    }
}

/// The winner of a pixel's aggregated costs `sx` (smallest `min_s`, not saturated): the first
/// index of the minimum, unless a cost more than one disparity away is within the uniqueness
/// margin (`uniq` = 100 - uniqueness, %) of it: too close to it is ambiguous (None).
#[inline(always)]
fn unique_winner(sx: &[i16], min_s: i16, uniq: i32) -> Option<usize> {
    // The first index of the minimum: the smallest of (cost << 16 | index), one vectorised
    // reduction instead of a search that exits at a hard-to-predict place.
    let d = (sx
        .iter()
        .zip(0i32..)
        .map(|(&v, i)| ((v as i32) << 16) | i)
        .fold(i32::MAX, i32::min)
        & 0xFFFF) as usize;
    let low = sx[..d.saturating_sub(1)]
        .iter()
        .copied()
        .fold(MAX_COST, i16::min);
    let high = sx
        .get(d + 2..)
        .unwrap_or(&[])
        .iter()
        .copied()
        .fold(MAX_COST, i16::min);
    let rival = low.min(high);
    ((rival as i32) * uniq >= (min_s as i32) * 100).then_some(d)
}

/// The winner `d`'s disparity in 1/16 px (from 0): the parabola through its neighbours' costs,
/// rounded as OpenCV rounds it; the whole disparity at either end of the range.
#[inline(always)]
fn subpixel(sx: &[i16], d: usize) -> i32 {
    if 0 < d && d + 1 < sx.len() {
        let (a, b, m) = (sx[d - 1] as i32, sx[d + 1] as i32, sx[d] as i32);
        let denom2 = (a + b - 2 * m).max(1);
        d as i32 * DISP_SCALE + ((a - b) * DISP_SCALE + denom2) / (denom2 * 2)
    } else {
        d as i32 * DISP_SCALE
    }
}

/// The left-right check of one row's disparities over the columns `xs`: rounding each disparity
/// down and up, at least one of the right image's winners there (`disp2`) must agree within
/// disp12; else it is `invalid`.
#[inline(always)]
fn left_right_check(
    row: &mut [i16],
    disp2: &[i16],
    e: &Effective,
    invalid: i16,
    xs: std::ops::Range<usize>,
) {
    let w = row.len();
    for (x, px) in row.iter_mut().enumerate().take(xs.end).skip(xs.start) {
        let d1 = *px as i32;
        if d1 == invalid as i32 {
            continue;
        }
        let lo = d1 >> DISP_SHIFT;
        let hi = (d1 + DISP_SCALE - 1) >> DISP_SHIFT;
        let bad = |dd: i32| {
            let xx = x as i32 - dd;
            (0..w as i32).contains(&xx) && {
                let d2 = disp2[xx as usize] as i32;
                d2 >= e.min_d && (d2 - dd).abs() > e.disp12
            }
        };
        if bad(lo) && bad(hi) {
            *px = invalid;
        }
    }
}

/// [`raw_disparity`]'s body, inlined into each instruction set's entry.
#[inline(always)]
fn raw_impl(left: &GrayImage, right: &GrayImage, params: &SgbmParams) -> Disparity {
    let e = params.effective();
    let (w, h) = (left.width, left.height);
    let invalid = ((e.min_d - 1) * DISP_SCALE) as i16;
    let mut out = Disparity {
        width: w,
        height: h,
        data: vec![invalid; w * h],
        invalid,
    };
    let min_x1 = e.max_d.max(0) as usize;
    let max_x1 = (w as i32 + e.min_d.min(0)).max(0) as usize;
    if min_x1 >= max_x1 || h == 0 {
        return out;
    }
    let width1 = max_x1 - min_x1;
    let dn = (e.max_d - e.min_d) as usize;
    // A path's slot: padding, MAX_COST, D costs (from LEAD on); the next slot's first value is
    // its second border.
    let stride = dn + LEAD;
    let (p1, p2) = (e.p1, e.p2);

    // Block sums: horizontal sums of each row's pixel costs in a ring of 2 half + 2 rows, their
    // vertical running sum (plus P2, which saves a subtraction per path) is C.
    let nrows = 2 * e.half + 2;
    let mut sums = BlockSums {
        pix: Aligned::new(width1 * dn, 0),
        ring: Aligned::new(nrows * width1 * dn, 0),
        cost_row: CostRow::new(w),
        nrows,
        width1,
        dn,
        xs: min_x1..max_x1,
    };
    let mut c = Aligned::new(width1 * dn, p2);

    // Paths: slots x + 1 for x in [0, width1), borders 0 and width1 + 1 (zero costs, zero minima).
    let slots = width1 + 2;
    let fresh = || path_row(slots, stride);
    // Direction 0 (left to right in the row) and directions 1-3 (from the row above: up-left,
    // up, up-right), for the previous and the current row; right to left needs only x + 1.
    let mut l0 = fresh();
    let mut prev123 = [fresh(), fresh(), fresh()];
    let mut cur123 = [fresh(), fresh(), fresh()];
    let mut min_prev = [vec![0i16; slots], vec![0i16; slots], vec![0i16; slots]];
    let mut min_cur = [vec![0i16; slots], vec![0i16; slots], vec![0i16; slots]];
    let mut min0 = vec![0i16; slots];
    let (mut r_prev, mut r_cur) = (path_row(1, stride), path_row(1, stride));
    let mut s = Aligned::new(width1 * dn, 0);
    let mut disp2 = vec![0i16; w];
    let mut disp2cost = vec![0i16; w];
    let uniq = 100 - e.uniqueness;

    for y in 0..h {
        // C for this row: on row 0 in full; below, column by column in the forward pass.
        let rows = sums.start_row(&mut c, left, right, y, &e);
        // (forward4 writes every S of the row: no clearing.)

        // Forward: left to right, and the three paths from the row above.
        let [c1, c2, c3] = &mut cur123;
        let [q1, q2, q3] = &prev123;
        for x in 0..width1 {
            let slot = x + 1;
            // (The split leaves the previous slot's second border, this slot's first value,
            // on its side.)
            let split = slot * stride + 1;
            let (before, after) = l0.split_at_mut(split);
            let prev = [
                slot_of(before, slot - 1, stride, dn),
                slot_of(q1, slot - 1, stride, dn),
                slot_of(q2, slot, stride, dn),
                slot_of(q3, slot + 1, stride, dn),
            ];
            let delta = [
                min0[slot - 1].saturating_add(p2),
                min_prev[0][slot - 1].saturating_add(p2),
                min_prev[1][slot].saturating_add(p2),
                min_prev[2][slot + 1].saturating_add(p2),
            ];
            let interior = costs_of(slot, stride, dn);
            let cx = &mut c[x * dn..(x + 1) * dn];
            if let Some(rows) = rows {
                sums.update_column(cx, rows, x);
            }
            let m = forward4(
                cx,
                prev,
                delta,
                p1,
                [
                    &mut after[interior.start - split..interior.end - split],
                    &mut c1[interior.clone()],
                    &mut c2[interior.clone()],
                    &mut c3[interior],
                ],
                &mut s[x * dn..(x + 1) * dn],
            );
            min0[slot] = m[0];
            min_cur[0][slot] = m[1];
            min_cur[1][slot] = m[2];
            min_cur[2][slot] = m[3];
        }

        // Backward: right to left, the winner, uniqueness, sub-pixel, the right image's winners.
        let row = &mut out.data[y * w..(y + 1) * w];
        disp2.fill(invalid);
        disp2cost.fill(MAX_COST);
        r_prev[costs_of(0, stride, dn)].fill(0);
        let mut r_min = 0i16;
        for x in (0..width1).rev() {
            let cx = &c[x * dn..(x + 1) * dn];
            let delta = r_min.saturating_add(p2);
            let sx = &mut s[x * dn..(x + 1) * dn];
            let (m, min_s) = backward(
                cx,
                slot_of(&r_prev, 0, stride, dn),
                delta,
                p1,
                &mut r_cur[costs_of(0, stride, dn)],
                sx,
            );
            r_min = m;
            std::mem::swap(&mut r_prev, &mut r_cur);
            // The first smallest cost (none when every cost saturated, as in OpenCV), and the
            // smallest more than one disparity away from it: too close to it is ambiguous.
            if min_s == MAX_COST {
                continue;
            }
            let Some(d) = unique_winner(sx, min_s, uniq) else {
                continue;
            };
            let best = d as i32;
            let x2 = (x + min_x1) as i32 - best - e.min_d;
            if (0..w as i32).contains(&x2) && disp2cost[x2 as usize] > min_s {
                disp2cost[x2 as usize] = min_s;
                disp2[x2 as usize] = (best + e.min_d) as i16;
            }
            row[x + min_x1] = (subpixel(sx, d) + e.min_d * DISP_SCALE) as i16;
        }
        left_right_check(row, &disp2, &e, invalid, min_x1..max_x1);

        std::mem::swap(&mut prev123, &mut cur123);
        std::mem::swap(&mut min_prev, &mut min_cur);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn texture(w: usize, h: usize, shift: i64) -> GrayImage {
        GrayImage::from_fn(w, h, |x, y| {
            let x = x as i64 + shift;
            let y = y as i64;
            (((x * 7919 + y * 104_729) % 211 + (x * x + 3 * y) % 37).rem_euclid(256)) as u8
        })
    }

    #[test]
    fn a_shifted_texture_gives_its_shift_everywhere_it_can() {
        let (w, h) = (120, 50);
        let p = SgbmParams {
            num_disparities: 32,
            block_size: 5,
            ..SgbmParams::default()
        };
        for shift in [3, 11, 20] {
            let d = sgbm(&texture(w, h, 0), &texture(w, h, shift), &p).unwrap();
            let mut right = 0;
            let mut total = 0;
            for y in 3..h - 3 {
                for x in 40..w - 3 {
                    total += 1;
                    if d.get_px(x, y) == Some(shift as f64) {
                        right += 1;
                    }
                }
            }
            assert!(
                right * 100 >= total * 99,
                "shift {shift}: {right} of {total}"
            );
            // Never matched: the leftmost num_disparities columns.
            assert!((0..32).all(|x| d.get_px(x, 25).is_none()));
        }
    }

    #[test]
    fn flat_images_give_no_depth() {
        // OpenCV 5.0 gives disparity 0 on every pixel it matches of a flat pair (the image's end
        // columns, which carry the derivative's shift in both images, are the only feature, and
        // the paths carry it across): never a finite depth.
        let img = GrayImage::from_fn(200, 30, |_, _| 128);
        let d = sgbm(&img, &img, &SgbmParams::default()).unwrap();
        assert_eq!(
            d.valid_count(),
            136 * 30,
            "OpenCV matches these 4080 pixels"
        );
        assert!(d.data.iter().all(|&v| v == 0 || v == d.invalid));
        let z = super::super::disparity_to_depth(&d, 500.0, 0.1);
        assert_eq!(z.valid_count(), 0);
    }

    #[test]
    fn aligned_buffers_start_on_a_vector_boundary_and_hold_their_fill() {
        for n in [1, 17, 130, 144 * 9 + 16, 1 << 16] {
            let mut b = Aligned::new(n, 7);
            assert_eq!(b.len(), n);
            assert_eq!(b.as_ptr() as usize % 32, 0, "n = {n}");
            assert!(b.iter().all(|&v| v == 7));
            b[n - 1] = -3;
            assert_eq!(b.last(), Some(&-3));
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        let a = GrayImage::new(40, 20);
        let b = GrayImage::new(41, 20);
        assert!(matches!(
            sgbm(&a, &b, &SgbmParams::default()),
            Err(StereoError::Size(_))
        ));
        for p in [
            SgbmParams {
                num_disparities: 20,
                ..SgbmParams::default()
            },
            SgbmParams {
                block_size: 4,
                ..SgbmParams::default()
            },
            SgbmParams {
                block_size: 31,
                ..SgbmParams::default()
            },
        ] {
            assert!(
                matches!(sgbm(&a, &a, &p), Err(StereoError::Params(_))),
                "{p:?}"
            );
        }
        // Narrower than the search range: no disparity anywhere, no panic.
        let d = sgbm(&a, &a, &SgbmParams::default()).unwrap();
        assert_eq!(d.valid_count(), 0);
    }
}
