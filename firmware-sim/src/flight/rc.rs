//! `run --rc FILE.csv`: the pilot's receiver, scripted. Columns
//! `t,roll,pitch,throttle,yaw,arm,kill,mode`, and optionally `link`:
//!
//! | column | unit, range | channel (0-based, AETR, `firmware::arming::ChannelMap`) |
//! |---|---|---|
//! | `t` | s, from 0, increasing | |
//! | `roll`, `pitch`, `yaw` | stick, -1 to 1 | 0, 1, 3: 1500 + 500 stick us |
//! | `throttle` | stick, 0 (low) to 1 | 2: 1000 + 1000 stick us |
//! | `arm`, `kill` | switch, 0 or 1 | 4 and 6: 1000 or 2000 us |
//! | `mode` | `hold` or `trajectory` (0 or 1) | 5: 1000 or 2000 us |
//! | `link` | 0 (lost) or 1 (default) | no channels at all while 0 |
//!
//! Each row holds from its time until the next; before the first row the receiver is not
//! linked. The channels go through the board's own conversion (`firmware::arming::pilot`) to
//! the arming machine. The position controllers fly the mode's reference, not the sticks;
//! roll, pitch and yaw are carried on their channels as a receiver would.

use crate::fileerr::FileError;
use std::path::Path;

/// The columns, in the order the rows keep them.
const COLUMNS: [&str; 9] = [
    "t", "roll", "pitch", "throttle", "yaw", "arm", "kill", "mode", "link",
];

/// One row of the script.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RcRow {
    /// From this time, s.
    pub t: f64,
    /// Sticks: roll, pitch, yaw (-1 to 1), throttle (0 to 1).
    pub roll: f64,
    /// Pitch stick.
    pub pitch: f64,
    /// Throttle stick.
    pub throttle: f64,
    /// Yaw stick.
    pub yaw: f64,
    /// The arm switch on.
    pub arm: bool,
    /// The kill switch on.
    pub kill: bool,
    /// The mode switch on the trajectory (off: hold).
    pub trajectory: bool,
    /// The receiver linked.
    pub link: bool,
}

impl RcRow {
    /// The 16 channels, us, as CRSF delivers them.
    pub fn channels(&self) -> [f32; 16] {
        let stick = |v: f64| (1500.0 + 500.0 * v) as f32;
        let switch = |on: bool| if on { 2000.0 } else { 1000.0 };
        let mut us = [1500.0f32; 16];
        us[0] = stick(self.roll);
        us[1] = stick(self.pitch);
        us[2] = (1000.0 + 1000.0 * self.throttle) as f32;
        us[3] = stick(self.yaw);
        us[4] = switch(self.arm);
        us[5] = switch(self.trajectory);
        us[6] = switch(self.kill);
        us
    }
}

/// A pilot's script.
#[derive(Clone, Debug, PartialEq)]
pub struct RcScript {
    source: String,
    rows: Vec<RcRow>,
}

impl RcScript {
    /// Read `path`; a bad file is refused with the file, the line and the column.
    pub fn read(path: &Path) -> Result<Self, FileError> {
        let src = std::fs::read_to_string(path).map_err(|e| FileError {
            path: path.into(),
            line: None,
            field: Some("--rc".into()),
            message: format!("cannot read: {e}"),
        })?;
        Self::parse(path, &src)
    }

    /// The rows, from code.
    pub fn from_rows(source: &str, rows: Vec<RcRow>) -> Self {
        Self {
            source: source.into(),
            rows,
        }
    }

    /// Where it came from.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// The rows.
    pub fn rows(&self) -> &[RcRow] {
        &self.rows
    }

    /// The channels at `t_s`, or `None` while the link is down (and before the first row).
    pub fn at(&self, t_s: f64) -> Option<[f32; 16]> {
        let i = self.rows.partition_point(|r| r.t <= t_s);
        let row = self.rows.get(i.checked_sub(1)?)?;
        row.link.then(|| row.channels())
    }

    /// Parse the text of a script.
    pub fn parse(path: &Path, src: &str) -> Result<Self, FileError> {
        let err = |line: Option<usize>, field: &str, message: String| {
            crate::fileerr::csv_error(path, line, field, message)
        };
        let (header, records) = crate::fileerr::csv_rows(path, src)?;
        let col = |name: &str| header.iter().position(|h| h == name);
        let mut idx = [None; 9];
        for (k, name) in COLUMNS.iter().enumerate() {
            idx[k] = col(name);
            if idx[k].is_none() && *name != "link" {
                return Err(err(Some(1), name, "missing column".into()));
            }
        }
        if let Some(extra) = header.iter().find(|h| !COLUMNS.contains(h)) {
            return Err(err(Some(1), extra, "unknown column".into()));
        }
        let mut rows: Vec<RcRow> = Vec::new();
        for (line, rec) in records {
            // The field of column `k`, and an error naming the line and the column.
            let field = |k: usize| -> Option<(&str, usize)> {
                idx[k].map(|c| (rec.get(c).unwrap_or(""), c + 1))
            };
            let bad = |k: usize, c: usize, text: &str, want: &str| {
                err(
                    Some(line),
                    COLUMNS[k],
                    format!("column {c}: `{text}` is not {want}"),
                )
            };
            let number = |k: usize, lo: f64, hi: f64| -> Result<f64, FileError> {
                let (text, c) = field(k).unwrap_or(("", 0));
                text.parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite() && (lo..=hi).contains(v))
                    .ok_or_else(|| bad(k, c, text, &format!("a number from {lo} to {hi}")))
            };
            let switch = |k: usize, names: [&str; 2]| -> Result<bool, FileError> {
                let Some((text, c)) = field(k) else {
                    return Ok(true);
                };
                match text {
                    "0" => Ok(false),
                    "1" => Ok(true),
                    t if t == names[0] => Ok(false),
                    t if t == names[1] => Ok(true),
                    _ => Err(bad(k, c, text, &format!("{} or {}", names[0], names[1]))),
                }
            };
            let row = RcRow {
                t: number(0, 0.0, f64::MAX)?,
                roll: number(1, -1.0, 1.0)?,
                pitch: number(2, -1.0, 1.0)?,
                throttle: number(3, 0.0, 1.0)?,
                yaw: number(4, -1.0, 1.0)?,
                arm: switch(5, ["0", "1"])?,
                kill: switch(6, ["0", "1"])?,
                trajectory: switch(7, ["hold", "trajectory"])?,
                link: switch(8, ["0", "1"])?,
            };
            if let Some(prev) = rows.last() {
                if row.t <= prev.t {
                    let c = idx[0].map_or(1, |c| c + 1);
                    return Err(err(
                        Some(line),
                        "t",
                        format!("column {c}: {} s is not after {} s", row.t, prev.t),
                    ));
                }
            }
            rows.push(row);
        }
        if rows.is_empty() {
            return Err(err(None, "t", "the script has no rows".into()));
        }
        Ok(Self {
            source: path.display().to_string(),
            rows,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware::arming::{pilot, ChannelMap, Mode};

    fn parse(src: &str) -> Result<RcScript, FileError> {
        RcScript::parse(Path::new("rc.csv"), src)
    }

    #[test]
    fn rows_hold_until_the_next_and_the_link_drops_the_channels() {
        let s = parse(
            "t,roll,pitch,throttle,yaw,arm,kill,mode,link\n\
             0,0,0,0,0,0,0,hold,1\n\
             1,0.5,0,0.02,0,1,0,trajectory,1\n\
             2,0,0,0,0,1,0,1,0\n",
        )
        .unwrap();
        assert_eq!(s.at(-0.1), None);
        let p = pilot(&s.at(0.5).unwrap(), &ChannelMap::default());
        assert_eq!((p.arm, p.kill, p.mode), (false, false, Mode::Hold));
        let us = s.at(1.5).unwrap();
        assert_eq!(us[0], 1750.0);
        let p = pilot(&us, &ChannelMap::default());
        assert_eq!((p.arm, p.kill, p.mode), (true, false, Mode::Trajectory));
        assert!((p.throttle - 0.02).abs() < 1e-6);
        assert_eq!(s.at(2.0), None);
        assert_eq!(s.at(50.0), None);
    }

    #[test]
    fn the_link_column_is_optional() {
        let s = parse("t,roll,pitch,throttle,yaw,arm,kill,mode\n0,0,0,0,0,1,1,0\n").unwrap();
        let p = pilot(&s.at(0.0).unwrap(), &ChannelMap::default());
        assert!(p.arm && p.kill);
    }

    #[test]
    fn a_bad_script_names_the_line_and_the_column() {
        let head = "t,roll,pitch,throttle,yaw,arm,kill,mode\n";
        let cases = [
            ("0,0,0,0,0,2,0,hold\n", 2, "arm", "column 6"),
            ("0,0,0,1.5,0,0,0,hold\n", 2, "throttle", "column 4"),
            (
                "0,0,0,0,0,0,0,hold\n0,0,0,0,0,0,0,land\n",
                3,
                "mode",
                "column 8",
            ),
            (
                "0,0,0,0,0,0,0,hold\n0,0,0,0,0,0,0,hold\n",
                3,
                "t",
                "column 1",
            ),
            ("0,nan,0,0,0,0,0,hold\n", 2, "roll", "column 2"),
        ];
        for (body, line, field, column) in cases {
            let e = parse(&format!("{head}{body}")).unwrap_err();
            assert_eq!(e.line, Some(line), "{e}");
            assert_eq!(e.field.as_deref(), Some(field), "{e}");
            assert!(e.message.starts_with(column), "{e}");
        }
        let e = parse("t,roll,pitch,throttle,yaw,arm,kill\n0,0,0,0,0,0,0\n").unwrap_err();
        assert_eq!((e.line, e.field.as_deref()), (Some(1), Some("mode")));
        let e = parse("t,roll,pitch,throttle,yaw,arm,kill,mode,aux\n").unwrap_err();
        assert_eq!(e.field.as_deref(), Some("aux"));
        assert!(parse(head).is_err());
    }
}
