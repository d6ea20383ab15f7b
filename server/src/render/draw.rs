//! Anti-aliased shapes on a [`Canvas`]: lines, polylines, rings (solid and dashed), discs and
//! convex polygons. Each shape is a signed distance field sampled at pixel centres; a pixel's
//! coverage is how far the shape's edge lies past its centre, clamped to [0, 1].

use super::canvas::{Canvas, Color, PixelRect};

/// A point in canvas pixels (x right, y down); pixel (i, j) spans [i, i + 1) × [j, j + 1).
pub type Point = (f32, f32);

/// The pixels whose centres may lie within `reach` of the box spanned by `points`,
/// clipped to the canvas's clip rectangle.
fn reach_box(canvas: &Canvas, points: impl IntoIterator<Item = Point>, reach: f32) -> PixelRect {
    let (mut x0, mut y0, mut x1, mut y1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
    for (x, y) in points {
        x0 = x0.min(x);
        y0 = y0.min(y);
        x1 = x1.max(x);
        y1 = y1.max(y);
    }
    if x0 > x1 || !(x0.is_finite() && y0.is_finite() && x1.is_finite() && y1.is_finite()) {
        return PixelRect::new(0, 0, 0, 0);
    }
    let left = (x0 - reach - 1.0).floor().max(-1.0e6) as i32;
    let top = (y0 - reach - 1.0).floor().max(-1.0e6) as i32;
    let right = (x1 + reach + 1.0).ceil().min(1.0e6) as i32;
    let bottom = (y1 + reach + 1.0).ceil().min(1.0e6) as i32;
    PixelRect::new(left, top, right - left, bottom - top).intersect(canvas.clip())
}

/// Distance from `p` to the segment `a`–`b`.
fn distance_to_segment(p: Point, a: Point, b: Point) -> f32 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (cx, cy) = (a.0 + t * dx, a.1 + t * dy);
    ((p.0 - cx).powi(2) + (p.1 - cy).powi(2)).sqrt()
}

/// Coverage of a pixel whose centre lies `outside` px beyond a shape's edge (negative inside).
fn coverage(outside: f32) -> f32 {
    (0.5 - outside).clamp(0.0, 1.0)
}

/// Calls `paint(x, y, centre)` for every pixel of `rect`, with the pixel's centre.
fn for_each_pixel(rect: PixelRect, mut paint: impl FnMut(i32, i32, Point)) {
    for y in rect.y..rect.y + rect.height {
        for x in rect.x..rect.x + rect.width {
            paint(x, y, (x as f32 + 0.5, y as f32 + 0.5));
        }
    }
}

/// A straight line of `width` px from `a` to `b` with round caps.
pub fn line(canvas: &mut Canvas, a: Point, b: Point, width: f32, color: Color) {
    polyline(canvas, &[a, b], width, color);
}

/// A connected line of `width` px through `points`, with round joins and caps. The covered
/// pixels are collected first and blended once, so a translucent line does not darken where
/// its segments overlap.
pub fn polyline(canvas: &mut Canvas, points: &[Point], width: f32, color: Color) {
    let half = width / 2.0;
    let rect = reach_box(canvas, points.iter().copied(), half);
    if rect.width == 0 || rect.height == 0 || points.is_empty() {
        return;
    }
    let mut mask = vec![0f32; (rect.width * rect.height) as usize];
    let segments: Vec<(Point, Point)> = if points.len() == 1 {
        vec![(points[0], points[0])]
    } else {
        points.windows(2).flat_map(|w| pieces(w[0], w[1])).collect()
    };
    for (a, b) in segments {
        let seg = reach_box(canvas, [a, b], half).intersect(rect);
        for_each_pixel(seg, |x, y, c| {
            let cov = coverage(distance_to_segment(c, a, b) - half);
            let m = &mut mask[((y - rect.y) * rect.width + (x - rect.x)) as usize];
            *m = m.max(cov);
        });
    }
    for_each_pixel(rect, |x, y, _| {
        let m = mask[((y - rect.y) * rect.width + (x - rect.x)) as usize];
        if m > 0.0 {
            canvas.blend(x, y, color, m);
        }
    });
}

/// Segments longer than this are drawn as pieces of at most this length: a piece's pixels
/// are those of its own bounding box, so a long diagonal costs its length, not the area of
/// its box. (Shorter segments, every one of an ordinary trail, are drawn whole.)
const PIECE: f32 = 64.0;

/// The segment `a`–`b` as pieces of at most [`PIECE`] px. Together they cover exactly the
/// segment, so the coverage of every pixel is the same as the whole segment's.
fn pieces(a: Point, b: Point) -> impl Iterator<Item = (Point, Point)> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len = (dx * dx + dy * dy).sqrt();
    let n = if len.is_finite() && len > PIECE {
        // Beyond a canvas's diagonal many times over, the pieces would be off the canvas.
        (len / PIECE).ceil().min(1.0e4) as u32
    } else {
        1
    };
    (0..n).map(move |i| {
        let at = |k: u32| {
            if k == n {
                b
            } else {
                let t = k as f32 / n as f32;
                (a.0 + dx * t, a.1 + dy * t)
            }
        };
        (at(i), at(i + 1))
    })
}

/// The part of the segment `a`–`b` within `rect` grown by `margin` px (Liang–Barsky), or
/// `None` when it misses it.
fn clip_segment(a: Point, b: Point, rect: PixelRect, margin: f32) -> Option<(Point, Point)> {
    let (x0, y0) = (rect.x as f32 - margin, rect.y as f32 - margin);
    let (x1, y1) = (
        (rect.x + rect.width) as f32 + margin,
        (rect.y + rect.height) as f32 + margin,
    );
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0f32, 1f32);
    for (p, q) in [
        (-dx, a.0 - x0),
        (dx, x1 - a.0),
        (-dy, a.1 - y0),
        (dy, y1 - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    (t0 <= t1 && t0.is_finite() && t1.is_finite()).then_some((
        (a.0 + t0 * dx, a.1 + t0 * dy),
        (a.0 + t1 * dx, a.1 + t1 * dy),
    ))
}

/// A line from `a` to `b` drawn as dashes of `dash` px separated by gaps of `gap` px.
pub fn dashed_line(
    canvas: &mut Canvas,
    a: Point,
    b: Point,
    width: f32,
    dash: f32,
    gap: f32,
    color: Color,
) {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len = (dx * dx + dy * dy).sqrt();
    let period = dash + gap;
    if !(len > 0.0 && len.is_finite() && dash > 0.0 && period.is_finite()) {
        return;
    }
    // Only the part on the canvas is dashed: a line that reaches far off it (a track estimate
    // thousands of kilometres away) costs no more than one across it. Dashes keep their phase.
    let Some((ca, cb)) = clip_segment(a, b, canvas.clip(), width + period) else {
        return;
    };
    // Positions along the line in f64: far from `a`, f32 could not step by one period.
    let (dx, dy, len, period) = (
        f64::from(dx),
        f64::from(dy),
        f64::from(len),
        f64::from(period),
    );
    let along = |p: Point| {
        ((f64::from(p.0) - f64::from(a.0)) * dx + (f64::from(p.1) - f64::from(a.1)) * dy) / len
    };
    let (first, last) = (along(ca).max(0.0), along(cb).min(len));
    let k0 = (first / period).floor();
    // The clipped part is at most the canvas's diagonal plus margins: a bounded count.
    let count = ((last - first) / period).ceil().clamp(0.0, 1.0e5) as u32 + 1;
    let p = |t: f64| {
        (
            (f64::from(a.0) + dx * t / len) as f32,
            (f64::from(a.1) + dy * t / len) as f32,
        )
    };
    for i in 0..count {
        let s = (k0 + f64::from(i)) * period;
        if s >= last {
            break;
        }
        let e = (s + f64::from(dash)).min(len);
        line(canvas, p(s.max(0.0)), p(e), width, color);
    }
}

/// A circle outline of radius `radius` and stroke `width` px around `centre`. With `dash` =
/// Some((on, off)) the outline is drawn as arcs of `on` px separated by `off` px.
pub fn ring(
    canvas: &mut Canvas,
    centre: Point,
    radius: f32,
    width: f32,
    dash: Option<(f32, f32)>,
    color: Color,
) {
    let half = width / 2.0;
    let reach = radius + half;
    let rect = reach_box(
        canvas,
        [
            (centre.0 - reach, centre.1 - reach),
            (centre.0 + reach, centre.1 + reach),
        ],
        0.0,
    );
    for_each_pixel(rect, |x, y, c| {
        let (dx, dy) = (c.0 - centre.0, c.1 - centre.1);
        let d = (dx * dx + dy * dy).sqrt();
        let mut cov = coverage((d - radius).abs() - half);
        if cov <= 0.0 {
            return;
        }
        if let Some((on, off)) = dash {
            // Arc length from the top of the circle, clockwise on screen.
            let theta = dx.atan2(-dy).rem_euclid(std::f32::consts::TAU);
            let s = (theta * radius).rem_euclid(on + off);
            if s > on {
                cov = 0.0;
            }
        }
        canvas.blend(x, y, color, cov);
    });
}

/// A filled disc of radius `radius` px around `centre`.
pub fn disc(canvas: &mut Canvas, centre: Point, radius: f32, color: Color) {
    let rect = reach_box(
        canvas,
        [
            (centre.0 - radius, centre.1 - radius),
            (centre.0 + radius, centre.1 + radius),
        ],
        0.0,
    );
    for_each_pixel(rect, |x, y, c| {
        let d = ((c.0 - centre.0).powi(2) + (c.1 - centre.1).powi(2)).sqrt();
        canvas.blend(x, y, color, coverage(d - radius));
    });
}

/// A filled convex polygon through `vertices` (either winding).
pub fn convex_polygon(canvas: &mut Canvas, vertices: &[Point], color: Color) {
    if vertices.len() < 3 {
        return;
    }
    // Twice the signed area fixes the winding so that every edge's outward normal is known.
    let area2: f32 = vertices
        .iter()
        .zip(vertices.iter().cycle().skip(1))
        .map(|(a, b)| a.0 * b.1 - b.0 * a.1)
        .sum();
    let sign = if area2 >= 0.0 { 1.0 } else { -1.0 };
    let edges: Vec<(Point, Point, f32)> = vertices
        .iter()
        .zip(vertices.iter().cycle().skip(1))
        .map(|(&a, &b)| {
            let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt().max(1e-6);
            (a, b, len)
        })
        .collect();
    let rect = reach_box(canvas, vertices.iter().copied(), 0.0);
    for_each_pixel(rect, |x, y, c| {
        // Signed distance to the polygon: the largest signed distance to an edge's line
        // (exact inside and along the edges, a slight underestimate near the corners).
        let outside = edges
            .iter()
            .map(|&(a, b, len)| {
                let cross = (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0);
                -sign * cross / len
            })
            .fold(f32::MIN, f32::max);
        canvas.blend(x, y, color, coverage(outside));
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    const BG: Color = Color::hex(0x000000);
    const INK: Color = Color::hex(0xff8000);

    #[test]
    fn a_disc_covers_its_centre_and_not_beyond_its_radius() {
        let mut c = Canvas::new(40, 40, BG);
        disc(&mut c, (20.0, 20.0), 5.0, INK);
        assert_eq!(c.pixel(20, 20), Some(INK));
        // Pixel (23, 20) has its centre 3.5 px out; (26, 20) 6.5 px.
        assert_eq!(c.pixel(23, 20), Some(INK));
        assert_eq!(c.pixel(26, 20), Some(BG));
        assert_eq!(c.pixel(20, 13), Some(BG));
    }

    #[test]
    fn a_ring_paints_its_radius_and_leaves_its_centre() {
        let mut c = Canvas::new(60, 60, BG);
        ring(&mut c, (30.0, 30.0), 20.0, 2.0, None, INK);
        assert_eq!(c.pixel(30, 30), Some(BG));
        // Pixel (49, 29) has its centre at (49.5, 29.5), 19.5 px from the centre.
        assert_eq!(c.pixel(49, 29), Some(INK));
        assert_eq!(c.pixel(30, 10), Some(INK));
        assert_eq!(c.pixel(53, 30), Some(BG));
    }

    #[test]
    fn a_dashed_ring_leaves_gaps() {
        let mut c = Canvas::new(60, 60, BG);
        ring(&mut c, (30.0, 30.0), 20.0, 2.0, Some((6.0, 6.0)), INK);
        let on_circle: Vec<Color> = (0..360)
            .map(|deg| {
                let t = (deg as f32).to_radians();
                let (x, y) = (30.0 + 19.5 * t.sin(), 30.0 - 19.5 * t.cos());
                c.pixel(x as i32, y as i32).expect("inside")
            })
            .collect();
        assert!(on_circle.contains(&INK));
        assert!(on_circle.contains(&BG));
    }

    #[test]
    fn a_line_covers_its_segment_only() {
        let mut c = Canvas::new(30, 10, BG);
        line(&mut c, (2.0, 5.0), (27.0, 5.0), 2.0, INK);
        assert_eq!(c.pixel(15, 4), Some(INK));
        assert_eq!(c.pixel(15, 7), Some(BG));
        assert_eq!(c.pixel(29, 4), Some(BG));
    }

    #[test]
    fn a_translucent_polyline_blends_once_where_segments_meet() {
        let mut c = Canvas::new(30, 30, BG);
        let ink = INK.with_alpha(128);
        polyline(&mut c, &[(5.0, 15.0), (15.0, 15.0), (15.0, 25.0)], 3.0, ink);
        let joint = c.pixel(15, 15).expect("inside");
        let middle = c.pixel(10, 15).expect("inside");
        assert_eq!(joint, middle);
        assert!(joint.r > 0 && joint.r < 255);
    }

    #[test]
    fn a_triangle_is_filled_inside_either_winding() {
        for tri in [
            [(5.0, 5.0), (25.0, 5.0), (15.0, 25.0)],
            [(5.0, 5.0), (15.0, 25.0), (25.0, 5.0)],
        ] {
            let mut c = Canvas::new(30, 30, BG);
            convex_polygon(&mut c, &tri, INK);
            assert_eq!(c.pixel(15, 10), Some(INK));
            assert_eq!(c.pixel(5, 20), Some(BG));
        }
    }
}
