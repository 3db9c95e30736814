//! Reader of OptiTrack Motive CSV exports (format version 1.2x, as
//! `shared/data/take3/optitrack.csv`): the position (and orientation) of one rigid body per
//! frame, frames where tracking was lost skipped and counted.
use std::path::Path;

use crate::error::{DataError, Result};

/// Number of header lines before the first frame in a Motive CSV export.
pub const MOTIVE_HEADER_LINES: usize = 7;

/// One tracked frame of the rigid body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotiveFrame {
    /// 1-based line in the file.
    pub line: usize,
    /// Motive's frame number.
    pub frame: u64,
    /// Motive's time of the frame, seconds from the start of the take.
    pub time_s: f64,
    /// Rigid-body position in the OptiTrack world frame, metres (converted from the export's
    /// length unit).
    pub position_m: [f64; 3],
    /// Orientation quaternion (x, y, z, w), when the export has it for every axis of this frame.
    pub rotation_xyzw: Option<[f64; 4]>,
    /// Motive's mean marker error for the body, metres, when present.
    pub marker_error_m: Option<f64>,
}

/// A rigid body's trajectory from one export.
#[derive(Debug, Clone, PartialEq)]
pub struct MotiveTake {
    /// The key/value pairs of the first header line (`Format Version`, `Take Name`, ...).
    pub metadata: Vec<(String, String)>,
    /// Name of the rigid body read.
    pub rigid_body: String,
    /// Frames with a position, in file order.
    pub frames: Vec<MotiveFrame>,
    /// Data lines skipped because the body's position was empty (tracking lost).
    pub skipped_empty: usize,
}

impl MotiveTake {
    /// A value of the first header line, e.g. `"Format Version"`.
    pub fn meta(&self, key: &str) -> Option<&str> {
        self.metadata
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// The body's position at `time_s` (Motive time), linearly interpolated between the two
    /// surrounding tracked frames. `None` outside the take, or when those frames are more than
    /// `max_gap_s` apart (tracking was lost in between).
    pub fn position_at(&self, time_s: f64, max_gap_s: f64) -> Option<[f64; 3]> {
        if !time_s.is_finite() {
            return None;
        }
        let i = self.frames.partition_point(|f| f.time_s <= time_s);
        if i == 0 {
            return None;
        }
        let a = &self.frames[i - 1];
        if a.time_s == time_s {
            return Some(a.position_m);
        }
        let b = self.frames.get(i)?;
        let dt = b.time_s - a.time_s;
        if dt <= 0.0 || dt > max_gap_s || max_gap_s.is_nan() {
            return None;
        }
        let w = (time_s - a.time_s) / dt;
        Some(std::array::from_fn(|k| {
            a.position_m[k] + w * (b.position_m[k] - a.position_m[k])
        }))
    }
}

/// Reads the first rigid body of a Motive CSV export.
pub fn read_motive_csv(path: impl AsRef<Path>) -> Result<MotiveTake> {
    read_motive_csv_body(path, None)
}

/// Reads the rigid body named `body` (or the first one when `None`) of a Motive CSV export.
pub fn read_motive_csv_body(path: impl AsRef<Path>, body: Option<&str>) -> Result<MotiveTake> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    parse_motive_csv(&text, body, path)
}

/// Column indices of the rigid body's fields.
struct Columns {
    position: [usize; 3],
    rotation: Option<[usize; 4]>,
    marker_error: Option<usize>,
    frame: usize,
    time: usize,
}

/// Parses the text of a Motive CSV export; `path` is only used in errors.
pub fn parse_motive_csv(text: &str, body: Option<&str>, path: &Path) -> Result<MotiveTake> {
    let lines: Vec<&str> = text
        .lines()
        .map(|l| l.strip_suffix('\r').unwrap_or(l))
        .collect();
    if lines.len() < MOTIVE_HEADER_LINES {
        return Err(DataError::format(
            path,
            lines.len(),
            format!(
                "a Motive export has {MOTIVE_HEADER_LINES} header lines, the file has {}",
                lines.len()
            ),
        ));
    }
    let meta_fields = crate::csv::split_line(lines[0]);
    if meta_fields.first().map(String::as_str) != Some("Format Version") {
        return Err(DataError::field(
            path,
            1,
            "Format Version",
            lines[0],
            "not a Motive CSV export (the first field must be `Format Version`)",
        ));
    }
    let metadata: Vec<(String, String)> = meta_fields
        .chunks(2)
        .filter(|c| !c[0].is_empty())
        .map(|c| (c[0].clone(), c.get(1).cloned().unwrap_or_default()))
        .collect();
    let version = metadata
        .iter()
        .find(|(k, _)| k == "Format Version")
        .map(|(_, v)| v.as_str())
        .unwrap_or("");
    if !version.starts_with("1.2") {
        return Err(DataError::field(
            path,
            1,
            "Format Version",
            version,
            "only Motive CSV format 1.2x is supported",
        ));
    }
    let scale = match metadata
        .iter()
        .find(|(k, _)| k == "Length Units")
        .map(|(_, v)| v.as_str())
    {
        None | Some("Meters") => 1.0,
        Some("Centimeters") => 0.01,
        Some("Millimeters") => 0.001,
        Some(other) => {
            return Err(DataError::field(
                path,
                1,
                "Length Units",
                other,
                "expected Meters, Centimeters or Millimeters",
            ));
        }
    };
    let types = crate::csv::split_line(lines[2]);
    let names = crate::csv::split_line(lines[3]);
    let kinds = crate::csv::split_line(lines[5]);
    let axes = crate::csv::split_line(lines[6]);
    let (rigid_body, cols) = find_columns(&types, &names, &kinds, &axes, body, path)?;

    let mut frames = Vec::new();
    let mut skipped_empty = 0;
    for (i, line) in lines.iter().enumerate().skip(MOTIVE_HEADER_LINES) {
        let line_no = i + 1;
        if line.trim().is_empty() {
            continue;
        }
        let f = crate::csv::split_line(line);
        let get = |c: usize| f.get(c).map(String::as_str).unwrap_or("");
        let num = |c: usize, field: &str| -> Result<Option<f64>> {
            let s = get(c);
            if s.is_empty() {
                return Ok(None);
            }
            match s.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(Some(v)),
                _ => Err(DataError::field(
                    path,
                    line_no,
                    field,
                    s,
                    "not a finite number",
                )),
            }
        };
        let frame = get(cols.frame).parse::<u64>().map_err(|_| {
            DataError::field(
                path,
                line_no,
                "Frame",
                get(cols.frame),
                "not a frame number",
            )
        })?;
        let time_s = num(cols.time, "Time (Seconds)")?
            .ok_or_else(|| DataError::field(path, line_no, "Time (Seconds)", "", "empty"))?;
        let mut position = [0.0; 3];
        let mut complete = true;
        for (k, axis) in ["X", "Y", "Z"].iter().enumerate() {
            match num(cols.position[k], &format!("{rigid_body} Position {axis}"))? {
                Some(v) => position[k] = v * scale,
                None => complete = false,
            }
        }
        if !complete {
            skipped_empty += 1;
            continue;
        }
        let rotation_xyzw = match cols.rotation {
            Some(rc) => {
                let mut q = [0.0; 4];
                let mut all = true;
                for (k, axis) in ["X", "Y", "Z", "W"].iter().enumerate() {
                    match num(rc[k], &format!("{rigid_body} Rotation {axis}"))? {
                        Some(v) => q[k] = v,
                        None => all = false,
                    }
                }
                all.then_some(q)
            }
            None => None,
        };
        let marker_error_m = match cols.marker_error {
            Some(c) => num(c, &format!("{rigid_body} Error Per Marker"))?.map(|v| v * scale),
            None => None,
        };
        if frames
            .last()
            .is_some_and(|f: &MotiveFrame| time_s < f.time_s)
        {
            return Err(DataError::field(
                path,
                line_no,
                "Time (Seconds)",
                get(cols.time),
                "time goes backwards",
            ));
        }
        frames.push(MotiveFrame {
            line: line_no,
            frame,
            time_s,
            position_m: position,
            rotation_xyzw,
            marker_error_m,
        });
    }
    Ok(MotiveTake {
        metadata,
        rigid_body,
        frames,
        skipped_empty,
    })
}

fn at(v: &[String], i: usize) -> &str {
    v.get(i).map(String::as_str).unwrap_or("")
}

fn find_columns(
    types: &[String],
    names: &[String],
    kinds: &[String],
    axes: &[String],
    body: Option<&str>,
    path: &Path,
) -> Result<(String, Columns)> {
    let frame = axes
        .iter()
        .position(|a| a == "Frame")
        .ok_or_else(|| DataError::field(path, 7, "Frame", at(axes, 0), "no `Frame` column"))?;
    let time = axes
        .iter()
        .position(|a| a == "Time (Seconds)")
        .ok_or_else(|| {
            DataError::field(
                path,
                7,
                "Time (Seconds)",
                at(axes, 1),
                "no `Time (Seconds)` column",
            )
        })?;
    let rigid_body = match body {
        Some(b) => b.to_string(),
        None => (0..types.len())
            .find(|&i| types[i] == "Rigid Body")
            .map(|i| at(names, i).to_string())
            .ok_or_else(|| DataError::format(path, 3, "no `Rigid Body` column in the export"))?,
    };
    let find = |kind: &str, axis: &str| -> Option<usize> {
        (0..axes.len()).find(|&i| {
            at(types, i) == "Rigid Body"
                && at(names, i) == rigid_body
                && at(kinds, i) == kind
                && at(axes, i) == axis
        })
    };
    let mut position = [0; 3];
    for (k, axis) in ["X", "Y", "Z"].iter().enumerate() {
        position[k] = find("Position", axis).ok_or_else(|| {
            DataError::format(
                path,
                6,
                format!("rigid body `{rigid_body}` has no Position {axis} column"),
            )
        })?;
    }
    let rot: Vec<Option<usize>> = ["X", "Y", "Z", "W"]
        .iter()
        .map(|a| find("Rotation", a))
        .collect();
    let rotation = match rot.as_slice() {
        [Some(x), Some(y), Some(z), Some(w)] => Some([*x, *y, *z, *w]),
        _ => None,
    };
    let marker_error = (0..axes.len()).find(|&i| {
        at(types, i) == "Rigid Body"
            && at(names, i) == rigid_body
            && at(kinds, i) == "Error Per Marker"
    });
    Ok((
        rigid_body,
        Columns {
            position,
            rotation,
            marker_error,
            frame,
            time,
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str = "Format Version,1.22,Take Name,t,Length Units,Meters\n\
        \n\
        ,,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Marker\n\
        ,,scum,scum,scum,scum,scum,scum,scum,scum,scum:Marker1\n\
        ,,\"ID\",\"ID\",\"ID\",\"ID\",\"ID\",\"ID\",\"ID\",\"ID\",\"ID\"\n\
        ,,Rotation,Rotation,Rotation,Rotation,Position,Position,Position,Error Per Marker,Position\n\
        Frame,Time (Seconds),X,Y,Z,W,X,Y,Z,,X\n";

    fn parse(body: &str) -> Result<MotiveTake> {
        parse_motive_csv(&format!("{HEADER}{body}"), None, Path::new("o.csv"))
    }

    #[test]
    fn reads_positions_and_skips_empty_frames() {
        let take = parse(
            "0,0.000000,0.1,0.2,0.3,0.9,1.0,2.0,3.0,0.0006,9\n\
             1,0.016667,,,,,,,,,9\n\
             2,0.033333,0.1,0.2,0.3,0.9,1.2,2.2,3.2,,9\n",
        )
        .unwrap();
        assert_eq!(take.rigid_body, "scum");
        assert_eq!(take.meta("Format Version"), Some("1.22"));
        assert_eq!(take.frames.len(), 2);
        assert_eq!(take.skipped_empty, 1);
        let f = take.frames[0];
        assert_eq!((f.line, f.frame), (8, 0));
        assert_eq!(f.position_m, [1.0, 2.0, 3.0]);
        assert_eq!(f.rotation_xyzw, Some([0.1, 0.2, 0.3, 0.9]));
        assert_eq!(f.marker_error_m, Some(0.0006));
        assert_eq!(take.frames[1].marker_error_m, None);
        // Interpolation across the lost frame when allowed, refused when the gap is too long.
        let p = take.position_at(0.0166665, 0.1).unwrap();
        assert!(
            (p[0] - 1.1).abs() < 1e-9 && (p[2] - 3.1).abs() < 1e-9,
            "{p:?}"
        );
        assert_eq!(take.position_at(0.02, 0.02), None);
        assert_eq!(take.position_at(-0.1, 1.0), None);
        assert_eq!(take.position_at(0.04, 1.0), None);
        assert_eq!(take.position_at(0.0, 1.0), Some([1.0, 2.0, 3.0]));
    }

    #[test]
    fn converts_millimetres() {
        let text = HEADER.replace("Meters", "Millimeters") + "0,0.0,0,0,0,1,1000,-500,20,,\n";
        let take = parse_motive_csv(&text, None, Path::new("o.csv")).unwrap();
        assert_eq!(take.frames[0].position_m, [1.0, -0.5, 0.02]);
    }

    #[test]
    fn errors_name_line_and_field() {
        let e = parse("0,0.0,0,0,0,1,1.0,abc,3.0,,\n").unwrap_err();
        assert!(
            e.to_string().contains("o.csv:8: field `scum Position Y`"),
            "{e}"
        );
        let e = parse("x,0.0,0,0,0,1,1.0,2,3.0,,\n").unwrap_err();
        assert!(e.to_string().contains("`Frame`"), "{e}");
        let e = parse("0,1.0,0,0,0,1,1,2,3,,\n1,0.5,0,0,0,1,1,2,3,,\n").unwrap_err();
        assert!(e.to_string().contains("o.csv:9"), "{e}");
        let e = parse_motive_csv("Format Version,1.22\n", None, Path::new("o.csv")).unwrap_err();
        assert!(e.to_string().contains("header lines"), "{e}");
        let e =
            parse_motive_csv(&HEADER.replace("1.22", "1.0"), None, Path::new("o.csv")).unwrap_err();
        assert!(e.to_string().contains("Format Version"), "{e}");
        let e = parse_motive_csv(HEADER, Some("other"), Path::new("o.csv")).unwrap_err();
        assert!(e.to_string().contains("`other` has no Position X"), "{e}");
    }
}
