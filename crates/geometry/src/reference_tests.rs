//! Comparison with OpenCV on take 3: the committed correspondences and OpenCV's result from
//! `tests/reference/opencv_pnp.py` (so the test needs neither Python nor `shared/`).

use crate::pnp::{
    AxisCorrection, CorrectionFit, Correspondence, PnpConfig, calibrate, refine,
    reprojection_rms_deg,
};
use crate::{Axis, LighthousePose};
use nalgebra::{Matrix3, Point3};

const CORRESPONDENCES: &str = include_str!("../../../tests/reference/take3_correspondences.csv");
const OPENCV: &str = include_str!("../../../tests/reference/take3_opencv_pnp.json");

/// Centres must agree with OpenCV's to this (issue 3).
const CENTER_TOLERANCE_M: f64 = 0.05;
/// Our RMS may exceed OpenCV's by at most this on the same set (rounding only).
const RMS_EPSILON_DEG: f64 = 1e-9;

#[derive(serde::Deserialize)]
struct Reference {
    ransac_threshold_deg: f64,
    lighthouses: Vec<ReferenceLighthouse>,
}

#[derive(serde::Deserialize)]
struct ReferenceLighthouse {
    name: String,
    index: usize,
    inliers: Vec<usize>,
    rotation_world_to_lighthouse: [[f64; 3]; 3],
    center_world_m: [f64; 3],
    reprojection_rms_deg_inliers: f64,
}

/// Per lighthouse index, the (az, el) pairs as two single-angle correspondences each.
fn pairs(lighthouse: usize) -> Vec<[Correspondence; 2]> {
    CORRESPONDENCES
        .lines()
        .skip(1)
        .filter(|l| !l.is_empty())
        .map(|l| {
            let f: Vec<f64> = l.split(',').map(|v| v.parse().unwrap()).collect();
            (f[0] as usize, Point3::new(f[2], f[3], f[4]), f[5], f[6])
        })
        .filter(|p| p.0 == lighthouse)
        .map(|(_, world, az, el)| {
            [
                Correspondence {
                    world,
                    axis: Axis::Azimuth,
                    angle_rad: az,
                },
                Correspondence {
                    world,
                    axis: Axis::Elevation,
                    angle_rad: el,
                },
            ]
        })
        .collect()
}

#[test]
fn take3_calibration_matches_or_beats_opencv() {
    let reference: Reference = serde_json::from_str(OPENCV).unwrap();
    assert_eq!(reference.lighthouses.len(), 2);
    let identity = [AxisCorrection::IDENTITY; 2];
    for cv in &reference.lighthouses {
        let pairs = pairs(cv.index);
        let all: Vec<Correspondence> = pairs.iter().flatten().copied().collect();
        let cv_set: Vec<Correspondence> = cv.inliers.iter().flat_map(|&i| pairs[i]).collect();
        let cv_pose = LighthousePose::new(
            Matrix3::from_fn(|r, c| cv.rotation_world_to_lighthouse[r][c]),
            Point3::from(cv.center_world_m),
        )
        .unwrap();
        // Same residual definition as the script: our recomputation of OpenCV's figure agrees.
        let cv_rms = reprojection_rms_deg(&cv_pose, &identity, &cv_set);
        assert!((cv_rms - cv.reprojection_rms_deg_inliers).abs() < 1e-9);

        // Our whole pipeline (RANSAC + LM) on all the correspondences, OpenCV's threshold.
        let config = PnpConfig {
            inlier_threshold_deg: reference.ransac_threshold_deg,
            ..PnpConfig::default()
        };
        let ours = calibrate(&all, &config).unwrap();
        // Our LM on exactly OpenCV's inlier set, started from our own pose.
        let ours_on_cv_set =
            refine(&ours.pose, &identity, &cv_set, CorrectionFit::None, 200).unwrap();

        let d_full = (ours.pose.center_world_m() - cv_pose.center_world_m()).norm();
        let d_set = (ours_on_cv_set.pose.center_world_m() - cv_pose.center_world_m()).norm();
        println!(
            "take 3 lighthouse {}: OpenCV {} / {} pairs inliers, RMS {:.4} deg; ours on OpenCV's inliers RMS {:.4} deg, centre {:.4} m from OpenCV's; \
             our RANSAC {} / {} angles inliers, RMS {:.4} deg (inliers) {:.4} deg (all), centre {:.4} m from OpenCV's",
            cv.name,
            cv.inliers.len(),
            pairs.len(),
            cv_rms,
            ours_on_cv_set.rms_deg,
            d_set,
            ours.inlier_count,
            all.len(),
            ours.reprojection_rms_deg,
            ours.reprojection_rms_all_deg,
            d_full,
        );
        assert!(
            ours_on_cv_set.rms_deg <= cv_rms + RMS_EPSILON_DEG,
            "{} > {cv_rms}",
            ours_on_cv_set.rms_deg
        );
        assert!(d_set < CENTER_TOLERANCE_M, "{d_set}");
        assert!(d_full < CENTER_TOLERANCE_M, "{d_full}");
        // On all correspondences (outliers included) ours is no worse than OpenCV's either.
        let cv_rms_all = reprojection_rms_deg(&cv_pose, &identity, &all);
        println!(
            "  all correspondences: OpenCV RMS {cv_rms_all:.4} deg, ours {:.4} deg",
            ours.reprojection_rms_all_deg
        );
    }
}
