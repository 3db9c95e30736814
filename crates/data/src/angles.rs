//! Reader of the recorded angle logs (`shared/data/*/angles.csv`): one radio report a row,
//! columns `azA_deg, elA_deg, azB_deg, elB_deg, mote_ticks`, exactly one angle column holding a
//! value and the others -1000. Failed packets and invalid values are kept and classified, never
//! dropped silently.
use std::path::Path;

use crate::csv::{numbered_lines, split_line};
use crate::error::{DataError, Result};
use crate::stream::AngleStream;

/// The value the logs use for "no angle in this column".
pub const NO_VALUE: f64 = -1000.0;

/// The tick rate that converts the seed logs' `mote_ticks` to seconds (FACTS.md §3).
pub const SEED_TICK_HZ: f64 = 10.82e6;

/// Why a row holds no usable measurement (or that it does).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum RowStatus {
    /// One angle inside (0, 180) degrees and a plausible tick count.
    Valid,
    /// Every column is -1000: the packet was not received.
    FailedPacket,
    /// `mote_ticks` is not a whole number in 0..2^32 (take 3's first row: 127.5; or -1000 with
    /// an angle present).
    BadTicks,
    /// No angle column, or more than one, holds a value.
    NotOneAngle,
    /// The angle is outside the open interval (0, 180) degrees (0, 195, 380, 577 occur), or NaN.
    AngleOutOfRange,
}

impl RowStatus {
    /// All statuses, in the order of [`AngleLogSummary::counts`].
    pub const ALL: [RowStatus; 5] = [
        RowStatus::Valid,
        RowStatus::FailedPacket,
        RowStatus::BadTicks,
        RowStatus::NotOneAngle,
        RowStatus::AngleOutOfRange,
    ];

    /// A short lower-case label.
    pub fn label(self) -> &'static str {
        match self {
            RowStatus::Valid => "valid",
            RowStatus::FailedPacket => "failed packet",
            RowStatus::BadTicks => "bad ticks",
            RowStatus::NotOneAngle => "not one angle",
            RowStatus::AngleOutOfRange => "angle out of (0, 180) deg",
        }
    }
}

/// The one angle a row holds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AngleValue {
    /// Which lighthouse and axis.
    pub stream: AngleStream,
    /// The angle in degrees as written (90 = boresight).
    pub deg: f64,
    /// The same in radians (pi/2 = boresight).
    pub rad: f64,
}

/// One data row of an angle log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AngleRow {
    /// 0-based index of the data row (the header is not counted): the `row` of truth_angles.csv.
    pub index: usize,
    /// 1-based line number in the file.
    pub line: usize,
    /// The mote's RF timer as written (a float in the file; whole numbers in good rows).
    pub mote_ticks: f64,
    /// The angle the row holds, when exactly one column holds a value (even if it is invalid).
    pub angle: Option<AngleValue>,
    /// Whether the row is a usable measurement, and if not why.
    pub status: RowStatus,
}

impl AngleRow {
    /// The angle and the tick count, when the row is a valid measurement.
    pub fn valid(&self) -> Option<(AngleValue, u32)> {
        match (self.status, self.angle) {
            // Valid implies whole, in range: the cast is exact.
            (RowStatus::Valid, Some(a)) => Some((a, self.mote_ticks as u32)),
            _ => None,
        }
    }

    /// Whether the row is a valid measurement.
    pub fn is_valid(&self) -> bool {
        self.status == RowStatus::Valid
    }

    /// Mote time in seconds at `tick_hz` (e.g. [`SEED_TICK_HZ`]).
    pub fn time_s(&self, tick_hz: f64) -> f64 {
        self.mote_ticks / tick_hz
    }
}

/// Counts of rows by status.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AngleLogSummary {
    /// All data rows.
    pub rows: usize,
    /// Rows per status, in the order of [`RowStatus::ALL`].
    pub counts: [usize; 5],
    /// Valid rows per stream, index `lighthouse * 2 + axis` (up to 4 lighthouses).
    pub valid_per_stream: [usize; 8],
}

impl AngleLogSummary {
    /// Summarises rows.
    pub fn of(rows: &[AngleRow]) -> Self {
        let mut s = AngleLogSummary {
            rows: rows.len(),
            ..Default::default()
        };
        for row in rows {
            let i = RowStatus::ALL
                .iter()
                .position(|x| *x == row.status)
                .unwrap_or(0);
            s.counts[i] += 1;
            if let Some(c) = row
                .valid()
                .and_then(|(a, _)| s.valid_per_stream.get_mut(a.stream.index()))
            {
                *c += 1;
            }
        }
        s
    }

    /// Number of rows with `status`.
    pub fn count(&self, status: RowStatus) -> usize {
        RowStatus::ALL
            .iter()
            .position(|x| *x == status)
            .map_or(0, |i| self.counts[i])
    }

    /// Rows that are not valid measurements.
    pub fn invalid(&self) -> usize {
        self.rows - self.count(RowStatus::Valid)
    }
}

impl std::fmt::Display for AngleLogSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} rows", self.rows)?;
        for (status, count) in RowStatus::ALL.iter().zip(self.counts) {
            if count > 0 {
                write!(f, ", {count} {}", status.label())?;
            }
        }
        Ok(())
    }
}

/// Reads an angle log. Hard errors (unreadable file, a header that is not
/// `<stream>_deg..., mote_ticks`, a wrong column count, a field that is not a number) name the
/// file, line and field; rows that parse but are unusable are returned with their
/// [`RowStatus`] (see [`AngleLogSummary`] to count them).
///
/// A file without a header line is read with the default columns `azA, elA, azB, elB`.
pub fn read_angle_log(path: impl AsRef<Path>) -> Result<Vec<AngleRow>> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    parse_angle_log(&text, path)
}

/// Parses the text of an angle log; `path` is only used in errors.
pub fn parse_angle_log(text: &str, path: &Path) -> Result<Vec<AngleRow>> {
    let mut lines = numbered_lines(text).filter(|(_, l)| !l.trim().is_empty());
    let Some((first_no, first)) = lines.next() else {
        return Ok(Vec::new());
    };
    let first_fields = split_line(first);
    let header_present = first_fields
        .first()
        .is_some_and(|f| f.parse::<f64>().is_err());
    let (streams, names) = if header_present {
        parse_header(&first_fields, path, first_no)?
    } else {
        let streams = AngleStream::TWO_LIGHTHOUSES.to_vec();
        let names = streams.iter().map(|s| format!("{s}_deg")).collect();
        (streams, names)
    };
    let mut rows = Vec::new();
    let mut parse_one = |line_no: usize, line: &str| -> Result<()> {
        let fields = split_line(line);
        let row = parse_row(&fields, &streams, &names, rows.len(), line_no, path)?;
        rows.push(row);
        Ok(())
    };
    if !header_present {
        parse_one(first_no, first)?;
    }
    for (line_no, line) in lines {
        parse_one(line_no, line)?;
    }
    Ok(rows)
}

fn parse_header(
    fields: &[String],
    path: &Path,
    line: usize,
) -> Result<(Vec<AngleStream>, Vec<String>)> {
    let Some((ticks, angle_cols)) = fields.split_last() else {
        return Err(DataError::format(path, line, "empty header"));
    };
    if ticks != "mote_ticks" {
        return Err(DataError::field(
            path,
            line,
            "header",
            ticks,
            "the last column must be `mote_ticks`",
        ));
    }
    if angle_cols.is_empty() {
        return Err(DataError::format(path, line, "no angle columns in header"));
    }
    let mut streams = Vec::new();
    for name in angle_cols {
        let stream = name
            .strip_suffix("_deg")
            .and_then(AngleStream::parse)
            .filter(|s| s.lighthouse < 4)
            .ok_or_else(|| {
                DataError::field(
                    path,
                    line,
                    "header",
                    name,
                    "expected an angle column like `azA_deg` (lighthouses A-D)",
                )
            })?;
        if streams.contains(&stream) {
            return Err(DataError::field(
                path,
                line,
                "header",
                name,
                "duplicate column",
            ));
        }
        streams.push(stream);
    }
    Ok((streams, angle_cols.to_vec()))
}

fn parse_row(
    fields: &[String],
    streams: &[AngleStream],
    names: &[String],
    index: usize,
    line: usize,
    path: &Path,
) -> Result<AngleRow> {
    if fields.len() != streams.len() + 1 {
        return Err(DataError::format(
            path,
            line,
            format!(
                "expected {} columns, found {}",
                streams.len() + 1,
                fields.len()
            ),
        ));
    }
    let number = |i: usize, name: &str| -> Result<f64> {
        fields[i]
            .parse::<f64>()
            .map_err(|_| DataError::field(path, line, name, &fields[i], "not a number"))
    };
    let mote_ticks = number(streams.len(), "mote_ticks")?;
    let mut present = Vec::with_capacity(1);
    for (i, (stream, name)) in streams.iter().zip(names).enumerate() {
        let deg = number(i, name)?;
        if deg != NO_VALUE {
            present.push(AngleValue {
                stream: *stream,
                deg,
                rad: deg.to_radians(),
            });
        }
    }
    let angle = if present.len() == 1 {
        Some(present[0])
    } else {
        None
    };
    let ticks_ok = mote_ticks.is_finite()
        && mote_ticks >= 0.0
        && mote_ticks <= f64::from(u32::MAX)
        && mote_ticks.fract() == 0.0;
    let status = if present.is_empty() && mote_ticks == NO_VALUE {
        RowStatus::FailedPacket
    } else if !ticks_ok {
        RowStatus::BadTicks
    } else if let Some(a) = angle {
        if a.deg > 0.0 && a.deg < 180.0 {
            RowStatus::Valid
        } else {
            RowStatus::AngleOutOfRange
        }
    } else {
        RowStatus::NotOneAngle
    };
    Ok(AngleRow {
        index,
        line,
        mote_ticks,
        angle,
        status,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use lighthouse_proto::Axis;

    fn parse(text: &str) -> Result<Vec<AngleRow>> {
        parse_angle_log(text, Path::new("test.csv"))
    }

    #[test]
    fn classifies_every_kind_of_row() {
        let text = "azA_deg,elA_deg,azB_deg,elB_deg,mote_ticks\n\
            -0.55081344,-1000,-1000,-1000,127.5\n\
            -1000,-1000,-1000,91.43071,537653400\n\
            -1000,-1000,-1000,-1000,-1000\n\
            0,-1000,-1000,-1000,0\n\
            -1000,195.0074,-1000,-1000,222276900\n\
            10,20,-1000,-1000,5\n\
            -1000,-1000,-1000,-1000,12\n";
        let rows = parse(text).unwrap();
        let statuses: Vec<_> = rows.iter().map(|r| r.status).collect();
        assert_eq!(
            statuses,
            vec![
                RowStatus::BadTicks,
                RowStatus::Valid,
                RowStatus::FailedPacket,
                RowStatus::AngleOutOfRange,
                RowStatus::AngleOutOfRange,
                RowStatus::NotOneAngle,
                RowStatus::NotOneAngle,
            ]
        );
        assert_eq!(rows[1].index, 1);
        assert_eq!(rows[1].line, 3);
        let (a, ticks) = rows[1].valid().unwrap();
        assert_eq!(a.stream, AngleStream::new(1, Axis::Elevation));
        assert_eq!(a.deg, 91.43071);
        assert!((a.rad - 91.43071f64.to_radians()).abs() < 1e-15);
        assert_eq!(ticks, 537_653_400);
        assert!(rows[0].valid().is_none());
        let s = AngleLogSummary::of(&rows);
        assert_eq!(s.rows, 7);
        assert_eq!(s.count(RowStatus::Valid), 1);
        assert_eq!(s.count(RowStatus::AngleOutOfRange), 2);
        assert_eq!(s.invalid(), 6);
        assert_eq!(s.valid_per_stream[3], 1);
        assert!(s.to_string().contains("1 failed packet"));
    }

    #[test]
    fn errors_name_file_line_and_field() {
        let err = parse("azA_deg,elA_deg,azB_deg,elB_deg,mote_ticks\n1,2,3,4,5\nx,1,2,3,4\n")
            .unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("test.csv:3"), "{msg}");
        assert!(msg.contains("azA_deg"), "{msg}");
        let err = parse("azA_deg,elA_deg,azB_deg,elB_deg,mote_ticks\n1,2,3\n").unwrap_err();
        assert!(
            err.to_string()
                .contains("test.csv:2: expected 5 columns, found 3")
        );
        let err = parse("azA_deg,foo,mote_ticks\n").unwrap_err();
        assert!(err.to_string().contains("`header`"), "{err}");
        let err = parse("azA_deg,elA_deg,ticks\n").unwrap_err();
        assert!(err.to_string().contains("mote_ticks"), "{err}");
    }

    #[test]
    fn reads_headerless_numpy_text() {
        let rows = parse("-1000 ,-1000,45.5,-1000,100\n90,-1000,-1000,-1000,200\r\n").unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].line, 1);
        assert_eq!(
            rows[0].angle.unwrap().stream,
            AngleStream::new(1, Axis::Azimuth)
        );
        assert!(rows.iter().all(|r| r.is_valid()));
    }

    #[test]
    fn missing_file_is_an_io_error_naming_it() {
        let err = read_angle_log("/nonexistent/angles.csv").unwrap_err();
        assert!(matches!(err, DataError::Io { .. }));
        assert!(err.to_string().contains("/nonexistent/angles.csv"));
    }
}
