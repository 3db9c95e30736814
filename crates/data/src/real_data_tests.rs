//! Reads the excerpts in `testdata/` (always) and the real recordings in `../shared/data/`
//! (skipped with a message when that directory is absent).
use std::path::PathBuf;

use crate::angles::{AngleLogSummary, RowStatus};
use crate::*;

fn testdata(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("testdata")
        .join(name)
}

/// `shared/data/<rel>` when it exists, else `None` after printing why the test is skipped.
fn shared(rel: &str) -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data")
        .join(rel);
    if p.exists() {
        Some(p)
    } else {
        eprintln!("SKIPPED: {} not found (shared/data absent)", p.display());
        None
    }
}

#[test]
fn excerpt_take3_angles_head() {
    let rows = read_angle_log(testdata("take3_angles_head.csv")).unwrap();
    let s = AngleLogSummary::of(&rows);
    assert_eq!(s.rows, 40);
    assert_eq!(
        rows[0].status,
        RowStatus::BadTicks,
        "take 3's corrupt first row"
    );
    assert_eq!(rows[0].mote_ticks, 127.5);
    assert_eq!(s.count(RowStatus::FailedPacket), 1);
    assert_eq!(s.count(RowStatus::Valid), 38);
    assert_eq!(rows[3].status, RowStatus::FailedPacket);
    assert_eq!(rows[3].line, 5);
}

#[test]
fn excerpt_take5_angles() {
    let rows = read_angle_log(testdata("take5_angles_excerpt.csv")).unwrap();
    let s = AngleLogSummary::of(&rows);
    assert_eq!(s.rows, 79);
    assert_eq!(s.count(RowStatus::Valid), 67);
    assert_eq!(s.count(RowStatus::AngleOutOfRange), 9);
    assert_eq!(s.count(RowStatus::FailedPacket), 3);
    // First row of take 5: elB = 380.2881, out of range but kept with its value.
    assert_eq!(rows[0].status, RowStatus::AngleOutOfRange);
    assert_eq!(rows[0].angle.unwrap().deg, 380.2881);
    assert_eq!(rows[0].angle.unwrap().stream.name(), "elB");
}

#[test]
fn excerpt_optitrack() {
    let take = read_motive_csv(testdata("take3_optitrack_excerpt.csv")).unwrap();
    assert_eq!(take.rigid_body, "scum");
    assert_eq!(take.meta("Format Version"), Some("1.22"));
    assert_eq!(take.meta("Length Units"), Some("Meters"));
    assert_eq!(take.frames.len() + take.skipped_empty, 25);
    assert_eq!(take.skipped_empty, 2);
    let first = take.frames[0];
    assert_eq!(first.frame, 340);
    assert_eq!(first.line, 8);
    assert!(take.frames.iter().all(|f| f.frame != 353 && f.frame != 364));
    // Rigid-body position, not a marker: plausible room coordinates.
    for f in &take.frames {
        assert!(f.position_m.iter().all(|v| v.abs() < 3.0), "{f:?}");
        let q = f.rotation_xyzw.unwrap();
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!((norm - 1.0).abs() < 1e-3, "quaternion norm {norm}");
    }
}

#[test]
fn excerpt_truth_angles_match_the_angle_log() {
    let rows = read_angle_log(testdata("take5_angles_excerpt.csv")).unwrap();
    let truth = read_truth_angles(testdata("take5_truth_excerpt.csv")).unwrap();
    assert!(!truth.is_empty());
    // The excerpt holds data rows 0..30 and 2132..=2180 of take 5 (indices 30.. of the excerpt).
    for t in &truth {
        let r = rows
            .iter()
            .find(|r| r.index + 2102 == t.row)
            .expect("truth row is in the excerpt");
        let a = r.angle.unwrap();
        assert_eq!(a.stream, t.stream);
        assert_eq!(a.deg, t.measured_deg);
        let expect_t = r.mote_ticks / angles::SEED_TICK_HZ - truth::TAKE5_TIME_OFFSET_S;
        assert!(
            (expect_t - t.time_s).abs() < 1e-5,
            "{expect_t} vs {}",
            t.time_s
        );
    }
}

#[test]
fn excerpt_block_truth_matches_its_rows() {
    let rows = read_angle_log(testdata("take5_block_angles.csv")).unwrap();
    let truth = read_truth_angles(testdata("take5_block_truth.csv")).unwrap();
    assert_eq!(rows.len(), 200);
    assert_eq!(
        truth.len(),
        rows.iter().filter(|r| r.angle.is_some()).count()
    );
    for t in &truth {
        let a = rows[t.row].angle.unwrap();
        assert_eq!(
            (a.stream, a.deg),
            (t.stream, t.measured_deg),
            "row {}",
            t.row
        );
    }
}

#[test]
fn excerpt_poses() {
    let poses = read_poses(testdata("take5_lighthouses.json")).unwrap();
    assert_eq!(poses.len(), 2);
    assert_eq!(poses[0].name, "A");
    assert_eq!(poses[1].name, "B");
    // The two lighthouses are about 0.54 m apart (the paper's 0.5 m baseline).
    let baseline = (poses[0].center_world_m - poses[1].center_world_m).norm();
    assert!((baseline - 0.54).abs() < 0.01, "{baseline}");
}

#[test]
fn real_take5_angles() {
    let Some(p) = shared("take5/angles.csv") else {
        return;
    };
    let rows = read_angle_log(p).unwrap();
    let s = AngleLogSummary::of(&rows);
    assert_eq!(s.rows, 5802, "README: 5802 rows");
    assert_eq!(
        s.count(RowStatus::FailedPacket),
        31,
        "README: 31 failed packets"
    );
    assert_eq!(
        s.count(RowStatus::Valid) + s.count(RowStatus::AngleOutOfRange),
        5771
    );
    assert!(s.count(RowStatus::AngleOutOfRange) > 0);
    // The first and last rows hold angles (the first one out of range).
    let span = (rows[5801].mote_ticks - rows[0].mote_ticks) / angles::SEED_TICK_HZ;
    assert!((span - 136.8).abs() < 1.0, "README: 136.8 s, got {span}");
    eprintln!("take5 angles: {s}");
}

#[test]
fn real_take3_angles_and_optitrack() {
    let (Some(a), Some(o)) = (shared("take3/angles.csv"), shared("take3/optitrack.csv")) else {
        return;
    };
    let rows = read_angle_log(a).unwrap();
    let s = AngleLogSummary::of(&rows);
    assert_eq!(s.rows, 1214, "README: 1214 rows");
    assert_eq!(rows[0].status, RowStatus::BadTicks);
    eprintln!("take3 angles: {s}");
    let take = read_motive_csv(o).unwrap();
    assert_eq!(
        take.frames.len() + take.skipped_empty,
        4378,
        "Total Exported Frames"
    );
    assert!(take.skipped_empty > 0);
    let dt = take.frames[1].time_s - take.frames[0].time_s;
    assert!((dt - 1.0 / 60.0).abs() < 1e-4, "60 Hz, got {dt}");
}

#[test]
fn real_take5_truth() {
    let (Some(a), Some(t)) = (shared("take5/angles.csv"), shared("take5/truth_angles.csv")) else {
        return;
    };
    let rows = read_angle_log(a).unwrap();
    let truth = read_truth_angles(t).unwrap();
    // One truth row for every row that holds an angle (valid or out of range).
    let with_angle = rows.iter().filter(|r| r.angle.is_some()).count();
    assert_eq!(truth.len(), with_angle);
    for t in &truth {
        assert_eq!(
            rows[t.row].angle.unwrap().deg,
            t.measured_deg,
            "row {}",
            t.row
        );
    }
}
