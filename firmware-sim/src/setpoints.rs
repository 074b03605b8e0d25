//! Time-stamped setpoints from a CSV file (`--trajectory FILE.csv`): columns `t,x,y,z,yaw`
//! (s, m, rad), optionally `vx,vy,vz` (m/s). Each axis is interpolated by a cubic: with the
//! velocities given, the cubic Hermite through the samples and those velocities; without them,
//! the natural cubic spline (continuous acceleration). The reference's velocity and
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

/// Slopes of the natural cubic spline through `(t, y)` (second derivative zero at both ends).
fn natural_slopes(t: &[f64], y: &[f64]) -> Vec<f64> {
    let n = t.len();
    if n == 2 {
        let m = (y[1] - y[0]) / (t[1] - t[0]);
        return vec![m, m];
    }
    // Second derivatives M: h_(i-1) M_(i-1) + 2 (h_(i-1) + h_i) M_i + h_i M_(i+1) = 6 (d_i - d_(i-1)).
    let h: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    let d: Vec<f64> = (0..n - 1).map(|i| (y[i + 1] - y[i]) / h[i]).collect();
    let mut diag = vec![0.0; n];
    let mut rhs = vec![0.0; n];
    let mut m = vec![0.0; n];
    // Thomas algorithm on the interior rows.
    for i in 1..n - 1 {
        diag[i] = 2.0 * (h[i - 1] + h[i]);
        rhs[i] = 6.0 * (d[i] - d[i - 1]);
        if i > 1 {
            let w = h[i - 1] / diag[i - 1];
            diag[i] -= w * h[i - 1];
            rhs[i] -= w * rhs[i - 1];
        }
    }
    for i in (1..n - 1).rev() {
        m[i] = (rhs[i] - if i + 1 < n - 1 { h[i] * m[i + 1] } else { 0.0 }) / diag[i];
    }
    let mut slope: Vec<f64> = (0..n - 1)
        .map(|i| d[i] - h[i] * (2.0 * m[i] + m[i + 1]) / 6.0)
        .collect();
    slope.push(d[n - 2] + h[n - 2] * (m[n - 2] + 2.0 * m[n - 1]) / 6.0);
    slope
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
        let err = |line: Option<usize>, field: &str, message: String| FileError {
            path: path.into(),
            line,
            field: Some(field.into()),
            message,
        };
        let mut rd = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .from_reader(src.as_bytes());
        let header = rd
            .headers()
            .map_err(|e| err(Some(1), "header", e.to_string()))?
            .clone();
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
        for rec in rd.records() {
            let rec = rec.map_err(|e| {
                err(
                    e.position().map(|p| p.line() as usize),
                    "row",
                    e.to_string(),
                )
            })?;
            let line = rec.position().map_or(0, |p| p.line() as usize);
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
                natural_slopes(&t, &y)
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
        // x = sin t sampled at 20 Hz: the natural spline's value, slope and curvature are the
        // sine's to the spline's O(h^4), O(h^3), O(h^2) away from the ends.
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
