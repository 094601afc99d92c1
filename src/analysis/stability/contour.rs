//! Marching squares: the level set `f = level` of a grid as line segments, linearly
//! interpolated along the edges of each square. Used to draw ρ = 1 over the heatmaps.

/// Segments of `grid[j][i] = level`, in grid coordinates `(i, j)` (fractional).
pub fn segments(grid: &[Vec<f64>], level: f64) -> Vec<[(f64, f64); 2]> {
    let mut out = Vec::new();
    let ny = grid.len();
    if ny < 2 {
        return out;
    }
    let nx = grid[0].len();
    // Where along the edge from a to b the level is crossed.
    let cross = |a: f64, b: f64| ((level - a) / (b - a)).clamp(0.0, 1.0);
    for j in 0..ny - 1 {
        for i in 0..nx - 1 {
            let v = [
                grid[j][i],
                grid[j][i + 1],
                grid[j + 1][i + 1],
                grid[j + 1][i],
            ];
            if v.iter().any(|x| !x.is_finite()) {
                continue;
            }
            let above = v.map(|x| x > level);
            // Corners in order (i,j), (i+1,j), (i+1,j+1), (i,j+1); edge k joins corner k
            // to corner k+1.
            let corner = [
                (i as f64, j as f64),
                (i as f64 + 1.0, j as f64),
                (i as f64 + 1.0, j as f64 + 1.0),
                (i as f64, j as f64 + 1.0),
            ];
            let mut pts = Vec::with_capacity(4);
            for k in 0..4 {
                let k2 = (k + 1) % 4;
                if above[k] != above[k2] {
                    let t = cross(v[k], v[k2]);
                    let (a, b) = (corner[k], corner[k2]);
                    pts.push((k, (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1))));
                }
            }
            match pts.len() {
                2 => out.push([pts[0].1, pts[1].1]),
                4 => {
                    // Saddle: the centre value decides which corners connect.
                    let centre = v.iter().sum::<f64>() / 4.0 > level;
                    let (a, b, c, d) = (pts[0].1, pts[1].1, pts[2].1, pts[3].1);
                    if centre == above[0] {
                        // Corners 0 and 2 join through the centre: cut off 1 and 3.
                        out.push([a, b]);
                        out.push([c, d]);
                    } else {
                        out.push([d, a]);
                        out.push([b, c]);
                    }
                }
                _ => {}
            }
        }
    }
    out
}
