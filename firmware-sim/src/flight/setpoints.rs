//! Time-stamped setpoints from a CSV file (`--trajectory FILE.csv`): columns `t,x,y,z,yaw`
//! (s, m, rad), optionally `vx,vy,vz` (m/s). Each axis is interpolated by a cubic: with the
//! velocities given, the cubic Hermite through the samples and those velocities; without them,
//! the not-a-knot cubic spline (continuous acceleration; exact for a cubic, ends included). The reference's velocity and
//! acceleration are the interpolant's own derivatives, never differences of the raw samples.
//! Before the first sample the first is held, after the last the last.

use crate::fileerr::FileError;
use bctt_core::{Reference, Trajectory};
use std::path::Path;

/// One interpolated axis: the samples and the slope at each.
#[derive(Clone, Debug, PartialEq)]
struct Axis {
    y: Vec<f64>,
    slope: Vec<f64>,
}

/// Slopes of the not-a-knot cubic spline through `(t, y)`: the third derivative is continuous
/// at the second and the second-to-last sample, so that the first and last two segments are
/// one cubic each. Any cubic comes back exactly, its derivatives at the ends too. (A natural
/// spline would force a zero acceleration at both ends, and the jerk it takes to leave that
/// zero in the first segments is what the reference feed-forward passes on.) Three samples
/// give the parabola through them, two the line.
fn not_a_knot_slopes(t: &[f64], y: &[f64]) -> Vec<f64> {
    let n = t.len();
    let h: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    let d: Vec<f64> = (0..n - 1).map(|i| (y[i + 1] - y[i]) / h[i]).collect();
    if n == 2 {
        return vec![d[0], d[0]];
    }
    // Second derivatives M, one per sample.
    let m = if n == 3 {
        vec![2.0 * (d[1] - d[0]) / (h[0] + h[1]); 3]
    } else {
        not_a_knot_curvatures(&h, &d)
    };
    let mut slope: Vec<f64> = (0..n - 1)
        .map(|i| d[i] - h[i] * (2.0 * m[i] + m[i + 1]) / 6.0)
        .collect();
    slope.push(d[n - 2] + h[n - 2] * (m[n - 2] + 2.0 * m[n - 1]) / 6.0);
    slope
}

/// The second derivatives of the not-a-knot spline (at least four samples), from the interval
/// lengths `h` and the chord slopes `d`. Interior rows are
/// `h_(i-1) M_(i-1) + 2 (h_(i-1) + h_i) M_i + h_i M_(i+1) = 6 (d_i - d_(i-1))`; the end rows
/// `h_1 M_0 - (h_0 + h_1) M_1 + h_0 M_2 = 0` (and their mirror) are eliminated into the first
/// and last interior rows, leaving a tridiagonal system for the Thomas algorithm.
fn not_a_knot_curvatures(h: &[f64], d: &[f64]) -> Vec<f64> {
    let n = h.len() + 1;
    let k = n - 2; // unknowns M_1 .. M_(n-2)
    let mut sub = vec![0.0; k];
    let mut diag = vec![0.0; k];
    let mut sup = vec![0.0; k];
    let mut rhs = vec![0.0; k];
    for j in 0..k {
        let i = j + 1;
        sub[j] = h[i - 1];
        diag[j] = 2.0 * (h[i - 1] + h[i]);
        sup[j] = h[i];
        rhs[j] = 6.0 * (d[i] - d[i - 1]);
    }
    // M_0 = ((h_0 + h_1) M_1 - h_0 M_2) / h_1, into row 1.
    let (h0, h1) = (h[0], h[1]);
    diag[0] += h0 * (h0 + h1) / h1;
    sup[0] -= h0 * h0 / h1;
    // M_(n-1) = ((h_(n-3) + h_(n-2)) M_(n-2) - h_(n-2) M_(n-3)) / h_(n-3), into row n-2.
    let (ha, hb) = (h[n - 3], h[n - 2]);
    diag[k - 1] += hb * (ha + hb) / ha;
    sub[k - 1] -= hb * hb / ha;
    // Thomas algorithm.
    for j in 1..k {
        let w = sub[j] / diag[j - 1];
        diag[j] -= w * sup[j - 1];
        rhs[j] -= w * rhs[j - 1];
    }
    let mut inner = vec![0.0; k];
    for j in (0..k).rev() {
        let next = if j + 1 < k {
            sup[j] * inner[j + 1]
        } else {
            0.0
        };
        inner[j] = (rhs[j] - next) / diag[j];
    }
    let first = ((h0 + h1) * inner[0] - h0 * inner[1]) / h1;
    let last = ((ha + hb) * inner[k - 1] - hb * inner[k - 2]) / ha;
    let mut m = Vec::with_capacity(n);
    m.push(first);
    m.extend_from_slice(&inner);
    m.push(last);
    m
}

/// Value and first three derivatives of the cubic Hermite from `(y0, m0)` to `(y1, m1)` over
/// `h` s, at `s` in [0, 1].
fn hermite(y0: f64, m0: f64, y1: f64, m1: f64, h: f64, s: f64) -> [f64; 4] {
    let (s2, s3) = (s * s, s * s * s);
    let p = (2.0 * s3 - 3.0 * s2 + 1.0) * y0
        + (s3 - 2.0 * s2 + s) * h * m0
        + (-2.0 * s3 + 3.0 * s2) * y1
        + (s3 - s2) * h * m1;
    let v = ((6.0 * s2 - 6.0 * s) * (y0 - y1)
        + (3.0 * s2 - 4.0 * s + 1.0) * h * m0
        + (3.0 * s2 - 2.0 * s) * h * m1)
        / h;
    let a = ((12.0 * s - 6.0) * (y0 - y1) + (6.0 * s - 4.0) * h * m0 + (6.0 * s - 2.0) * h * m1)
        / (h * h);
    let j = (12.0 * (y0 - y1) + 6.0 * h * (m0 + m1)) / (h * h * h);
    [p, v, a, j]
}

/// A setpoint track.
#[derive(Clone, Debug, PartialEq)]
pub struct Setpoints {
    source: String,
    t: Vec<f64>,
    /// x, y, z, yaw.
    axes: [Axis; 4],
}

const REQUIRED: [&str; 5] = ["t", "x", "y", "z", "yaw"];

impl Setpoints {
    /// Read `path`. A missing column, a field that is no finite number, or times that do not
    /// increase are refused with the file, the line and the column.
    pub fn read(path: &Path) -> Result<Self, FileError> {
        let src = std::fs::read_to_string(path).map_err(|e| FileError {
            path: path.into(),
            line: None,
            field: Some("--trajectory".into()),
            message: format!("cannot read: {e}"),
        })?;
        Self::parse(path, &src)
    }

    /// Parse the text of a setpoint file.
    pub fn parse(path: &Path, src: &str) -> Result<Self, FileError> {
        let err = |line: Option<usize>, field: &str, message: String| {
            crate::fileerr::csv_error(path, line, field, message)
        };
        let (header, records) = crate::fileerr::csv_rows(path, src)?;
        let col = |name: &str| header.iter().position(|h| h == name);
        let mut idx = [0usize; 5];
        for (k, name) in REQUIRED.iter().enumerate() {
            idx[k] = col(name).ok_or_else(|| err(Some(1), name, "missing column".into()))?;
        }
        let vel = ["vx", "vy", "vz"].map(col);
        let with_vel = vel.iter().all(Option::is_some);
        if vel.iter().any(Option::is_some) && !with_vel {
            return Err(err(Some(1), "vx", "give all of vx, vy, vz or none".into()));
        }
        let mut rows: Vec<[f64; 8]> = Vec::new();
        for (line, rec) in records {
            let mut row = [0.0; 8];
            let cols = idx.iter().copied().chain(vel.iter().flatten().copied());
            let names = REQUIRED.iter().chain(&["vx", "vy", "vz"]);
            for (k, (c, name)) in cols.zip(names).enumerate() {
                let text = rec.get(c).unwrap_or("");
                row[k] = text
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| {
                        err(Some(line), name, format!("`{text}` is not a finite number"))
                    })?;
            }
            if let Some(prev) = rows.last() {
                if row[0] <= prev[0] {
                    return Err(err(
                        Some(line),
                        "t",
                        format!("{} s is not after {} s", row[0], prev[0]),
                    ));
                }
            }
            rows.push(row);
        }
        if rows.len() < 2 {
            return Err(err(None, "t", "at least two setpoints are needed".into()));
        }
        let t: Vec<f64> = rows.iter().map(|r| r[0]).collect();
        let axis = |k: usize| {
            let y: Vec<f64> = rows.iter().map(|r| r[k]).collect();
            let slope = if with_vel && k <= 3 {
                rows.iter().map(|r| r[4 + k]).collect()
            } else {
                not_a_knot_slopes(&t, &y)
            };
            Axis { y, slope }
        };
        Ok(Self {
            source: path.display().to_string(),
            axes: [axis(1), axis(2), axis(3), axis(4)],
            t,
        })
    }

    /// Setpoints read.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// Whether there are none (never true of a parsed track).
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// The file it came from.
    pub fn source(&self) -> &str {
        &self.source
    }
}

impl Trajectory for Setpoints {
    fn sample(&self, t_s: f32) -> Reference {
        let t = f64::from(t_s);
        let n = self.t.len();
        let ends = |i: usize| {
            let p = |k: usize| self.axes[k].y[i] as f32;
            Reference::hover([p(0), p(1), p(2)], p(3))
        };
        if t <= self.t[0] {
            return ends(0);
        }
        if t >= self.t[n - 1] {
            return ends(n - 1);
        }
        let i = self
            .t
            .partition_point(|x| *x <= t)
            .saturating_sub(1)
            .min(n - 2);
        let h = self.t[i + 1] - self.t[i];
        let s = (t - self.t[i]) / h;
        let at = |k: usize| {
            let a = &self.axes[k];
            hermite(a.y[i], a.slope[i], a.y[i + 1], a.slope[i + 1], h, s)
        };
        let mut r = Reference::default();
        for k in 0..3 {
            let [p, v, a, j] = at(k);
            r.position[k] = p as f32;
            r.velocity[k] = v as f32;
            r.acceleration[k] = a as f32;
            r.jerk[k] = j as f32;
        }
        let [yaw, yaw_rate, _, _] = at(3);
        r.yaw = yaw as f32;
        r.yaw_rate = yaw_rate as f32;
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sampled_sine_comes_back_with_its_derivatives() {
        // x = sin t sampled at 20 Hz: the spline's value, slope and curvature are the sine's
        // to the spline's O(h^4), O(h^3), O(h^2).
        let mut src = String::from("t,x,y,z,yaw\n");
        for k in 0..=200 {
            let t = k as f64 * 0.05;
            src.push_str(&format!("{t},{},0,1,0\n", t.sin()));
        }
        let s = Setpoints::parse(Path::new("sine.csv"), &src).unwrap();
        for t in [2.0f32, 3.33, 7.01] {
            let r = s.sample(t);
            let t = f64::from(t);
            assert!((f64::from(r.position[0]) - t.sin()).abs() < 1e-6, "{r:?}");
            assert!((f64::from(r.velocity[0]) - t.cos()).abs() < 1e-4, "{r:?}");
            assert!(
                (f64::from(r.acceleration[0]) + t.sin()).abs() < 5e-3,
                "{r:?}"
            );
        }
        assert_eq!(s.sample(-1.0).position, [0.0, 0.0, 1.0]);
    }

    #[test]
    fn a_cubic_comes_back_exactly_at_the_ends_too() {
        // y = 1 + 2 t - 3 t^2 + 0.5 t^3 at uneven times, 3 to 6 samples: the not-a-knot spline
        // is that cubic on every segment, its derivatives included (a natural spline would
        // read a zero acceleration at t = 0 instead of -6). Tolerances are f32 round-off of
        // values of order 10.
        let c = |t: f64| {
            [
                1.0 + 2.0 * t - 3.0 * t * t + 0.5 * t.powi(3),
                2.0 - 6.0 * t + 1.5 * t * t,
                -6.0 + 3.0 * t,
                3.0,
            ]
        };
        let times = [0.0, 0.3, 1.0, 1.4, 2.5, 3.0];
        for n in 4..=times.len() {
            let mut src = String::from("t,x,y,z,yaw\n");
            for t in &times[..n] {
                src.push_str(&format!("{t},{},0,1,0\n", c(*t)[0]));
            }
            let s = Setpoints::parse(Path::new("cubic.csv"), &src).unwrap();
            for t in [0.001f32, 0.2, 0.9, 1.2, times[n - 1] as f32 - 0.001] {
                let r = s.sample(t);
                let w = c(f64::from(t));
                let got = [r.position[0], r.velocity[0], r.acceleration[0], r.jerk[0]];
                for (g, w) in got.iter().zip(w) {
                    assert!(
                        (f64::from(*g) - w).abs() < 2e-4 * (1.0 + w.abs()),
                        "n {n}, t {t}: {got:?} vs {w:?}"
                    );
                }
            }
        }
        // Three samples: the parabola through them.
        let s = Setpoints::parse(
            Path::new("p.csv"),
            "t,x,y,z,yaw\n0,0,0,1,0\n1,1,0,1,0\n3,9,0,1,0\n",
        )
        .unwrap();
        let r = s.sample(2.0);
        assert!(
            (r.position[0] - 4.0).abs() < 1e-5 && (r.acceleration[0] - 2.0).abs() < 1e-5,
            "{r:?}"
        );
    }

    #[test]
    fn given_velocities_are_used() {
        let src = "t,x,y,z,yaw,vx,vy,vz\n0,0,0,1,0,1,0,0\n1,1,0,1,0,1,0,0\n";
        let s = Setpoints::parse(Path::new("v.csv"), src).unwrap();
        let r = s.sample(0.5);
        assert!((r.position[0] - 0.5).abs() < 1e-6 && (r.velocity[0] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn bad_files_name_the_line_and_the_column() {
        let e = Setpoints::parse(Path::new("a.csv"), "t,x,y,z\n0,0,0,0\n").unwrap_err();
        assert_eq!((e.line, e.field.as_deref()), (Some(1), Some("yaw")), "{e}");
        let e = Setpoints::parse(Path::new("b.csv"), "t,x,y,z,yaw\n0,0,0,1,0\n1,nan,0,1,0\n")
            .unwrap_err();
        assert_eq!((e.line, e.field.as_deref()), (Some(3), Some("x")), "{e}");
        let e = Setpoints::parse(Path::new("c.csv"), "t,x,y,z,yaw\n0,0,0,1,0\n0,1,0,1,0\n")
            .unwrap_err();
        assert_eq!((e.line, e.field.as_deref()), (Some(3), Some("t")), "{e}");
        let e = Setpoints::parse(
            Path::new("d.csv"),
            "t,x,y,z,yaw,vx\n0,0,0,1,0,1\n1,0,0,1,0,1\n",
        )
        .unwrap_err();
        assert_eq!(e.field.as_deref(), Some("vx"), "{e}");
    }
}
