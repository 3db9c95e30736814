//! The measurement stream an evaluation runs over: angle-log rows turned into time-ordered
//! tracker measurements, each remembering the log row it came from.
use lighthouse_data::AngleRow;
use lighthouse_track::Measurement;
use lighthouse_track::clock::TickUnwrap;

/// One measurement fed to the tracker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalMeasurement {
    /// The measurement, its `time_s` on the mote clock (ticks / tick rate).
    pub measurement: Measurement,
    /// The 0-based data row of the angle log it came from, when it came from one.
    pub row: Option<usize>,
}

/// The valid rows of an angle log as measurements in time order.
///
/// `time_s = unwrapped mote_ticks / tick_hz`: a valid tick count more than 2^31 below the
/// previous valid one (in file order) is taken as a wrap of the 32-bit timer
/// ([`TickUnwrap::follow`]). Rows are then
/// sorted by time (stable, so equal times keep file order). Invalid rows are not included;
/// count them with [`lighthouse_data::AngleLogSummary`].
pub fn measurements_from_log(rows: &[AngleRow], tick_hz: f64) -> Vec<EvalMeasurement> {
    let mut ticks = TickUnwrap::default();
    let mut out: Vec<EvalMeasurement> = Vec::with_capacity(rows.len());
    for row in rows {
        let Some((angle, raw)) = row.valid() else {
            continue;
        };
        out.push(EvalMeasurement {
            measurement: Measurement {
                lighthouse: angle.stream.lighthouse,
                axis: angle.stream.axis,
                angle_rad: angle.rad,
                time_s: ticks.follow(raw) as f64 / tick_hz,
            },
            row: Some(row.index),
        });
    }
    out.sort_by(|a, b| a.measurement.time_s.total_cmp(&b.measurement.time_s));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use lighthouse_data::angles::parse_angle_log;
    use std::path::Path;

    #[test]
    fn keeps_valid_rows_in_time_order_and_unwraps() {
        let text = "azA_deg,elA_deg,azB_deg,elB_deg,mote_ticks\n\
                    90,-1000,-1000,-1000,4294967000\n\
                    -1000,-1000,-1000,-1000,-1000\n\
                    -1000,80,-1000,-1000,100\n\
                    0,-1000,-1000,-1000,0\n\
                    -1000,-1000,70,-1000,50\n";
        let rows = parse_angle_log(text, Path::new("t.csv")).unwrap();
        let m = measurements_from_log(&rows, 1e6);
        assert_eq!(m.len(), 3);
        // The two small tick counts come after the wrap (row 2 then row 4 by time: 50 < 100).
        assert_eq!(
            m.iter().map(|x| x.row.unwrap()).collect::<Vec<_>>(),
            vec![0, 4, 2]
        );
        assert!((m[2].measurement.time_s - (4_294_967_296.0 + 100.0) / 1e6).abs() < 1e-9);
        assert_eq!(m[0].measurement.lighthouse, 0);
        assert!((m[1].measurement.angle_rad - 70f64.to_radians()).abs() < 1e-15);
    }
}
