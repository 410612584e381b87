//! The matcher's post-filters, as OpenCV applies them after `StereoSGBM`'s winners: a 3x3 median
//! (`cv::medianBlur`, borders replicated; the invalid value takes part like any other) and the
//! speckle filter (`cv::filterSpeckles`).

use super::sgbm::Disparity;

/// The median of nine values by a fixed exchange network (Paeth's 19-exchange median, as in
/// Devillard's "Fast median search").
#[inline(always)]
fn med9(mut p: [i16; 9]) -> i16 {
    #[inline(always)]
    fn s(p: &mut [i16; 9], a: usize, b: usize) {
        let (x, y) = (p[a], p[b]);
        p[a] = x.min(y);
        p[b] = x.max(y);
    }
    s(&mut p, 1, 2);
    s(&mut p, 4, 5);
    s(&mut p, 7, 8);
    s(&mut p, 0, 1);
    s(&mut p, 3, 4);
    s(&mut p, 6, 7);
    s(&mut p, 1, 2);
    s(&mut p, 4, 5);
    s(&mut p, 7, 8);
    s(&mut p, 0, 3);
    s(&mut p, 5, 8);
    s(&mut p, 4, 7);
    s(&mut p, 3, 6);
    s(&mut p, 1, 4);
    s(&mut p, 2, 5);
    s(&mut p, 4, 7);
    s(&mut p, 4, 2);
    s(&mut p, 6, 4);
    s(&mut p, 4, 2);
    p[4]
}

/// The 3x3 median of the map, borders replicated.
pub fn median3(d: &mut Disparity) {
    let (w, h) = (d.width, d.height);
    if w == 0 || h == 0 {
        return;
    }
    let src = d.data.clone();
    let col = |x: i64| x.clamp(0, w as i64 - 1) as usize;
    for y in 0..h {
        let rows = [
            &src[y.saturating_sub(1) * w..][..w],
            &src[y * w..][..w],
            &src[(y + 1).min(h - 1) * w..][..w],
        ];
        let out = &mut d.data[y * w..(y + 1) * w];
        let at = |x: usize| {
            let (a, b, c) = (col(x as i64 - 1), x, col(x as i64 + 1));
            med9([
                rows[0][a], rows[0][b], rows[0][c], rows[1][a], rows[1][b], rows[1][c], rows[2][a],
                rows[2][b], rows[2][c],
            ])
        };
        out[0] = at(0);
        out[w - 1] = at(w - 1);
        if w < 3 {
            continue;
        }
        // The interior without clamps: nine shifted slices of one length, which vectorises.
        let n = w - 2;
        let s = |r: usize, dx: usize| &rows[r][dx..dx + n];
        let (a0, a1, a2) = (s(0, 0), s(0, 1), s(0, 2));
        let (b0, b1, b2) = (s(1, 0), s(1, 1), s(1, 2));
        let (c0, c1, c2) = (s(2, 0), s(2, 1), s(2, 2));
        for (i, o) in out[1..w - 1].iter_mut().enumerate() {
            *o = med9([
                a0[i], a1[i], a2[i], b0[i], b1[i], b2[i], c0[i], c1[i], c2[i],
            ]);
        }
    }
}

/// Removes speckles: every 4-connected region of valid pixels (neighbours differing by at most
/// `max_diff`, in the map's 1/16 px) of at most `max_size` pixels becomes invalid.
pub fn filter_speckles(d: &mut Disparity, max_size: usize, max_diff: i32) {
    let (w, h) = (d.width, d.height);
    let bad = d.invalid;
    let mut label = vec![0u32; w * h];
    let mut stack: Vec<usize> = Vec::new();
    let mut members: Vec<usize> = Vec::new();
    let mut next = 0u32;
    for start in 0..w * h {
        if d.data[start] == bad || label[start] != 0 {
            continue;
        }
        next += 1;
        label[start] = next;
        stack.clear();
        members.clear();
        stack.push(start);
        while let Some(p) = stack.pop() {
            members.push(p);
            let v = d.data[p] as i32;
            let (x, y) = (p % w, p / w);
            let mut visit = |q: usize| {
                if label[q] == 0 && d.data[q] != bad && (d.data[q] as i32 - v).abs() <= max_diff {
                    label[q] = next;
                    stack.push(q);
                }
            };
            if x + 1 < w {
                visit(p + 1);
            }
            if x > 0 {
                visit(p - 1);
            }
            if y + 1 < h {
                visit(p + w);
            }
            if y > 0 {
                visit(p - w);
            }
        }
        if members.len() <= max_size {
            for &p in &members {
                d.data[p] = bad;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_median_network_is_the_median() {
        let mut state = 12345u64;
        for _ in 0..2000 {
            let mut p = [0i16; 9];
            for v in p.iter_mut() {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                *v = ((state >> 33) % 21) as i16 - 10;
            }
            let mut sorted = p;
            sorted.sort_unstable();
            assert_eq!(med9(p), sorted[4], "{p:?}");
        }
    }

    /// The 3x3 median with the borders replicated, by sorting each pixel's nine neighbours.
    fn median3_by_sorting(d: &Disparity) -> Vec<i16> {
        let (w, h) = (d.width as i64, d.height as i64);
        let at = |x: i64, y: i64| d.data[(y.clamp(0, h - 1) * w + x.clamp(0, w - 1)) as usize];
        let mut out = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let mut p: Vec<i16> = (-1..=1)
                    .flat_map(|dy| (-1..=1).map(move |dx| (dx, dy)))
                    .map(|(dx, dy)| at(x + dx, y + dy))
                    .collect();
                p.sort_unstable();
                out.push(p[4]);
            }
        }
        out
    }

    #[test]
    fn the_median_filter_is_each_pixels_median_borders_replicated() {
        let mut state = 777u64;
        for (w, h) in [(1, 1), (1, 4), (2, 3), (3, 1), (3, 3), (17, 5), (40, 9)] {
            let data = (0..w * h)
                .map(|_| {
                    state = state
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    ((state >> 33) % 50) as i16 - 16
                })
                .collect();
            let mut d = Disparity {
                width: w,
                height: h,
                data,
                invalid: -16,
            };
            let want = median3_by_sorting(&d);
            median3(&mut d);
            assert_eq!(d.data, want, "{w} x {h}");
        }
    }

    #[test]
    fn small_regions_go_large_ones_stay() {
        let (w, h) = (10, 6);
        let mut d = Disparity {
            width: w,
            height: h,
            data: vec![-16; w * h],
            invalid: -16,
        };
        // A 3-pixel island of 100 and a 20-pixel block of 200 (one step of 32 inside).
        for x in 0..3 {
            d.data[w + x] = 100;
        }
        for y in 2..6 {
            for x in 5..10 {
                d.data[y * w + x] = if x < 8 { 200 } else { 232 };
            }
        }
        let mut a = d.clone();
        filter_speckles(&mut a, 5, 32);
        assert!((0..3).all(|x| a.data[w + x] == -16));
        assert_eq!(a.data[2 * w + 9], 232);
        // With a range below the step the block splits into 12 and 8 pixels: the 8 go.
        let mut b = d.clone();
        filter_speckles(&mut b, 10, 16);
        assert_eq!(b.data[2 * w + 9], -16);
        assert_eq!(b.data[2 * w + 5], 200);
    }
}
