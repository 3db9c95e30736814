//! Reader of `truth_angles.csv` (take 5): for every measurement of the angle log, the angle the
//! OptiTrack trajectory gives through the calibrated poses, at the measurement's time.
use std::path::Path;

use crate::csv::{numbered_lines, split_line};
use crate::error::{DataError, Result};
use crate::stream::AngleStream;

/// The header of a truth-angles file.
pub const TRUTH_HEADER: [&str; 5] = ["angle", "row", "time_s", "measured_deg", "truth_deg"];

/// Offset of take 5's aligned time: `time_s = mote_ticks / 10.82e6 - TAKE5_TIME_OFFSET_S`.
pub const TAKE5_TIME_OFFSET_S: f64 = 32.0492;

/// The interval of `time_s` where take 5's truth is valid (outside it is clamped).
pub const TAKE5_TRUTH_WINDOW_S: (f64, f64) = (0.0, 123.0);

/// One row of a truth-angles file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthAngle {
    /// 1-based line in the file.
    pub line: usize,
    /// Which angle stream.
    pub stream: AngleStream,
    /// 0-based data row of the angle log this truth belongs to.
    pub row: usize,
    /// Aligned time, seconds.
    pub time_s: f64,
    /// The measured angle (a copy of the angle log's value), degrees.
    pub measured_deg: f64,
    /// The ground-truth angle, degrees.
    pub truth_deg: f64,
}

/// Reads a truth-angles file (`angle,row,time_s,measured_deg,truth_deg`).
pub fn read_truth_angles(path: impl AsRef<Path>) -> Result<Vec<TruthAngle>> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    parse_truth_angles(&text, path)
}

/// Parses the text of a truth-angles file; `path` is only used in errors.
pub fn parse_truth_angles(text: &str, path: &Path) -> Result<Vec<TruthAngle>> {
    let mut lines = numbered_lines(text).filter(|(_, l)| !l.trim().is_empty());
    let Some((header_no, header)) = lines.next() else {
        return Err(DataError::format(path, 1, "empty file, expected a header"));
    };
    let fields = split_line(header);
    if fields != TRUTH_HEADER {
        return Err(DataError::field(
            path,
            header_no,
            "header",
            header,
            format!("expected `{}`", TRUTH_HEADER.join(",")),
        ));
    }
    let mut out = Vec::new();
    for (line, text) in lines {
        let f = split_line(text);
        if f.len() != TRUTH_HEADER.len() {
            return Err(DataError::format(
                path,
                line,
                format!("expected {} columns, found {}", TRUTH_HEADER.len(), f.len()),
            ));
        }
        let stream = AngleStream::parse(&f[0]).ok_or_else(|| {
            DataError::field(
                path,
                line,
                "angle",
                &f[0],
                "expected azA, elA, azB, elB, ...",
            )
        })?;
        let row = f[1]
            .parse::<usize>()
            .map_err(|_| DataError::field(path, line, "row", &f[1], "not a row index"))?;
        let number = |i: usize| -> Result<f64> {
            let v = f[i].parse::<f64>().map_err(|_| {
                DataError::field(path, line, TRUTH_HEADER[i], &f[i], "not a number")
            })?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(DataError::field(
                    path,
                    line,
                    TRUTH_HEADER[i],
                    &f[i],
                    "not finite",
                ))
            }
        };
        out.push(TruthAngle {
            line,
            stream,
            row,
            time_s: number(2)?,
            measured_deg: number(3)?,
            truth_deg: number(4)?,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use lighthouse_proto::Axis;

    #[test]
    fn parses_rows() {
        let text = "angle,row,time_s,measured_deg,truth_deg\n\
                    azA,14,-7.77983031,66.255295,71.1083445\n\
                    elB,5798,124.443674,93.40716,93.8567181\n";
        let rows = parse_truth_angles(text, Path::new("t.csv")).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].stream, AngleStream::new(0, Axis::Azimuth));
        assert_eq!(rows[0].row, 14);
        assert_eq!(rows[0].line, 2);
        assert_eq!(rows[1].stream, AngleStream::new(1, Axis::Elevation));
        assert_eq!(rows[1].time_s, 124.443674);
        assert_eq!(rows[1].truth_deg, 93.8567181);
    }

    #[test]
    fn errors_name_line_and_field() {
        let h = "angle,row,time_s,measured_deg,truth_deg\n";
        let e = parse_truth_angles(&format!("{h}azQQ,1,2,3,4\n"), Path::new("t.csv")).unwrap_err();
        assert!(e.to_string().contains("t.csv:2: field `angle`"), "{e}");
        let e = parse_truth_angles(&format!("{h}azA,-1,2,3,4\n"), Path::new("t.csv")).unwrap_err();
        assert!(e.to_string().contains("`row`"), "{e}");
        let e = parse_truth_angles(&format!("{h}azA,1,2,3,nan\n"), Path::new("t.csv")).unwrap_err();
        assert!(e.to_string().contains("`truth_deg`"), "{e}");
        let e = parse_truth_angles("a,b\n", Path::new("t.csv")).unwrap_err();
        assert!(e.to_string().contains("header"), "{e}");
    }
}
