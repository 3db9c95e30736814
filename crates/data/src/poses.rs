//! Reader and writer of lighthouse pose files (the JSON of `shared/data/take5/lighthouses.json`):
//! per lighthouse a name, the world-to-lighthouse rotation R (rows) and the centre C in the
//! world frame, metres; the projection is P = R [I | -C]. An optional `world_frame` records how
//! the world frame was chosen ([`WorldFrame`], written by `lighthouse frame`); files without it
//! load as before, and readers that do not know it ignore it.
use std::path::Path;

use lighthouse_geometry::RigidTransform;
use nalgebra::{Matrix3, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};

/// How far R Rᵀ may be from I (max abs element) and det R from 1 for R to count as a rotation.
pub const ROTATION_TOLERANCE: f64 = 1e-6;

/// Default `frame` text written by [`write_poses`].
pub const DEFAULT_FRAME: &str = "OptiTrack world frame, metres";
/// Default `projection` text written by [`write_poses`].
pub const DEFAULT_PROJECTION: &str = "P = R [I | -C]; image point (tan(az - pi/2), tan(el - pi/2))";

/// One lighthouse's pose with its name.
#[derive(Debug, Clone, PartialEq)]
pub struct NamedPose {
    /// The lighthouse's name (`A`, `B`, ...); its position in the file is its index.
    pub name: String,
    /// World-to-lighthouse rotation R.
    pub rotation_world_to_lighthouse: Matrix3<f64>,
    /// Centre of the lighthouse in the world frame, metres.
    pub center_world_m: Point3<f64>,
    /// The angle noise its calibration measured (`angle_noise` in the file, written by
    /// `lighthouse calibrate`); `None` in files without it.
    pub angle_noise: Option<AngleNoise>,
}

/// Per-axis statistics of a lighthouse's calibration residuals (measured minus predicted angle
/// at the calibrated pose and the reference positions), from which the trackers take their
/// starting angle noise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AngleNoise {
    /// Robust standard deviation of the residuals (1.4826 x median absolute deviation from
    /// the median), degrees, `[azimuth, elevation]`: what the trackers use.
    pub residual_std_deg: [f64; 2],
    /// The sample-to-sample part: 1.4826 x MAD of successive residual differences / sqrt 2,
    /// degrees (the rest of `residual_std_deg` varies slowly: calibration and reference error).
    pub jitter_std_deg: [f64; 2],
    /// Residuals per axis.
    pub samples: [usize; 2],
}

impl AngleNoise {
    /// Checks every figure is finite and positive.
    pub fn is_valid(&self) -> bool {
        self.residual_std_deg
            .iter()
            .chain(&self.jitter_std_deg)
            .all(|v| v.is_finite() && *v > 0.0)
    }
}

impl NamedPose {
    /// A named pose from a geometry pose.
    pub fn from_geometry(
        name: impl Into<String>,
        pose: &lighthouse_geometry::LighthousePose,
    ) -> Self {
        NamedPose {
            name: name.into(),
            rotation_world_to_lighthouse: *pose.rotation_world_to_lighthouse(),
            center_world_m: *pose.center_world_m(),
            angle_noise: None,
        }
    }

    /// The geometry pose (fails if R is not a rotation to geometry's tolerance, or not finite).
    pub fn to_geometry(
        &self,
    ) -> std::result::Result<lighthouse_geometry::LighthousePose, lighthouse_geometry::GeometryError>
    {
        lighthouse_geometry::LighthousePose::new(
            self.rotation_world_to_lighthouse,
            self.center_world_m,
        )
    }
}

/// A whole pose file.
#[derive(Debug, Clone, PartialEq)]
pub struct PosesFile {
    /// The file's description of the world frame.
    pub frame: Option<String>,
    /// The file's description of the projection.
    pub projection: Option<String>,
    /// How the world frame was chosen, when `lighthouse frame` (or `lighthouse calibrate
    /// --origin ...`) set it; `None` in files written before or without it.
    pub world_frame: Option<WorldFrame>,
    /// The poses, in file order (index 0 = A).
    pub lighthouses: Vec<NamedPose>,
}

/// How a world frame was defined.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FrameMethod {
    /// Three points given on the command line (origin, on +x, in the xy plane).
    ThreePoints,
    /// Three points measured live with a mote (averaged poses).
    Measured,
    /// A given rigid transform (e.g. a motion-capture frame).
    Transform,
}

impl FrameMethod {
    /// The name as written in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            FrameMethod::ThreePoints => "three-points",
            FrameMethod::Measured => "measured",
            FrameMethod::Transform => "transform",
        }
    }
}

/// The three points that defined a frame, in the frame before the change, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FramePoints {
    /// The new origin.
    pub origin: [f64; 3],
    /// A point on the new +x axis.
    pub on_x: [f64; 3],
    /// A point in the new xy plane, on the +y side.
    pub in_xy: [f64; 3],
}

/// A rigid transform as the file writes it: `X_new = rotation X_old + translation_m`
/// (`rotation` row by row).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FrameTransform {
    /// The rotation, rows.
    pub rotation: [[f64; 3]; 3],
    /// The translation, metres.
    pub translation_m: [f64; 3],
}

impl FrameTransform {
    /// The file form of `t`.
    pub fn from_rigid(t: &RigidTransform) -> FrameTransform {
        let (r, v) = (t.rotation(), t.translation());
        FrameTransform {
            rotation: std::array::from_fn(|row| std::array::from_fn(|col| r[(row, col)])),
            translation_m: [v.x, v.y, v.z],
        }
    }

    /// The transform (fails when it is not rigid, see [`RigidTransform::new`]).
    pub fn to_rigid(&self) -> std::result::Result<RigidTransform, lighthouse_geometry::FrameError> {
        RigidTransform::new(
            Matrix3::from_fn(|row, col| self.rotation[row][col]),
            Vector3::from(self.translation_m),
        )
    }
}

/// The record of the last world-frame change (`world_frame` in the file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldFrame {
    /// How the frame was defined.
    pub method: FrameMethod,
    /// The three points (methods `three-points` and `measured`), in the previous frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub points_m: Option<FramePoints>,
    /// Free text: e.g. the mote and the poses averaged per point, or the transform's file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    /// The transform applied: previous frame -> this frame.
    pub transform: FrameTransform,
    /// The frame the poses were in before the first recorded change (their calibration) ->
    /// this frame: `transform` composed with the previous record's `from_original`.
    pub from_original: FrameTransform,
    /// When the change was made, UTC (RFC 3339, e.g. `2026-12-17T11:00:00Z`).
    pub applied_utc: String,
}

/// What a frame change says about itself (the rest of [`WorldFrame`] is computed).
#[derive(Debug, Clone, PartialEq)]
pub struct FrameChange {
    /// How the frame was defined.
    pub method: FrameMethod,
    /// The three points, when the method has them.
    pub points_m: Option<FramePoints>,
    /// Free text.
    pub note: Option<String>,
    /// When, UTC, RFC 3339.
    pub applied_utc: String,
}

impl PosesFile {
    /// Each lighthouse's calibrated `[az, el]` noise (`residual_std_deg`), in file order, for
    /// `lighthouse_track::TrackerConfig::apply_file_noise`.
    pub fn angle_noise_deg(&self) -> Vec<Option<[f64; 2]>> {
        self.lighthouses
            .iter()
            .map(|p| p.angle_noise.map(|n| n.residual_std_deg))
            .collect()
    }

    /// Per lighthouse, the sample-to-sample part of its `angle_noise` (`jitter_std_deg`), in
    /// file order: `lighthouse_track::TrackerConfig::apply_file_jitter`.
    pub fn angle_jitter_deg(&self) -> Vec<Option<[f64; 2]>> {
        self.lighthouses
            .iter()
            .map(|p| p.angle_noise.map(|n| n.jitter_std_deg))
            .collect()
    }

    /// The same lighthouses in the frame `transform` maps to (`X_new = R X_old + t`): every
    /// pose moved with [`RigidTransform::apply_to_pose`], `world_frame` recording the change
    /// (composed with an earlier record's `from_original`), `frame` saying so. Fails (naming
    /// the lighthouse) if a pose in the file is not a rotation to geometry's tolerance.
    pub fn reframed(
        &self,
        transform: &RigidTransform,
        change: FrameChange,
    ) -> std::result::Result<PosesFile, lighthouse_geometry::GeometryError> {
        let lighthouses = self
            .lighthouses
            .iter()
            .map(|p| {
                let moved = transform.apply_to_pose(&p.to_geometry()?);
                // Angles do not change with the world frame: the noise stays.
                Ok(NamedPose {
                    angle_noise: p.angle_noise,
                    ..NamedPose::from_geometry(p.name.clone(), &moved)
                })
            })
            .collect::<std::result::Result<Vec<_>, lighthouse_geometry::GeometryError>>()?;
        let original = self
            .world_frame
            .as_ref()
            .and_then(|w| w.from_original.to_rigid().ok())
            .unwrap_or_else(RigidTransform::identity);
        Ok(PosesFile {
            frame: Some(format!(
                "world frame set by `lighthouse frame` ({}, see world_frame), metres",
                change.method.as_str()
            )),
            projection: self.projection.clone(),
            world_frame: Some(WorldFrame {
                method: change.method,
                points_m: change.points_m,
                note: change.note,
                transform: FrameTransform::from_rigid(transform),
                from_original: FrameTransform::from_rigid(&transform.after(&original)),
                applied_utc: change.applied_utc,
            }),
            lighthouses,
        })
    }
}

#[derive(Serialize, Deserialize)]
struct RawFile {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    frame: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    projection: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    world_frame: Option<WorldFrame>,
    lighthouses: Vec<RawPose>,
}

#[derive(Serialize, Deserialize)]
struct RawPose {
    name: String,
    rotation_world_to_lighthouse: [[f64; 3]; 3],
    center_world_m: [f64; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    angle_noise: Option<AngleNoise>,
}

/// The pose file of take 5 of the seed data (`shared/data/take5/lighthouses.json`, copied to
/// `crates/data/testdata/`): lighthouses A and B as calibrated for that recording. The one
/// copy of these numbers in the workspace; tests and benchmarks take the poses from here.
pub const TAKE5_JSON: &str = include_str!("../testdata/take5_lighthouses.json");

/// [`TAKE5_JSON`] parsed.
pub fn take5_file() -> PosesFile {
    // The text is compiled in and parsed by this crate's tests: it cannot fail at run time.
    parse_poses(TAKE5_JSON, Path::new("take5_lighthouses.json"))
        .expect("the compiled-in take 5 pose file parses")
}

/// The lighthouse poses of take 5 (index 0 = A, 1 = B), for geometry and tracking.
pub fn take5() -> Vec<lighthouse_geometry::LighthousePose> {
    take5_file()
        .lighthouses
        .iter()
        .map(|p| {
            p.to_geometry()
                .expect("the take 5 rotations are rotations to geometry's tolerance")
        })
        .collect()
}

/// Reads the poses of a pose file.
pub fn read_poses(path: impl AsRef<Path>) -> Result<Vec<NamedPose>> {
    Ok(read_poses_file(path)?.lighthouses)
}

/// Reads a whole pose file.
pub fn read_poses_file(path: impl AsRef<Path>) -> Result<PosesFile> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    parse_poses(&text, path)
}

/// Parses the text of a pose file; `path` is only used in errors. Checks that every rotation
/// is a proper rotation (to [`ROTATION_TOLERANCE`]) and every number is finite.
pub fn parse_poses(text: &str, path: &Path) -> Result<PosesFile> {
    let raw: RawFile = serde_json::from_str(text).map_err(|source| DataError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    if raw.lighthouses.is_empty() {
        return Err(DataError::field(
            path,
            line_of_nth(text, "\"lighthouses\"", 0),
            "lighthouses",
            "[]",
            "no lighthouse in the file",
        ));
    }
    let mut out = Vec::with_capacity(raw.lighthouses.len());
    for (i, p) in raw.lighthouses.into_iter().enumerate() {
        let r = Matrix3::from_fn(|row, col| p.rotation_world_to_lighthouse[row][col]);
        let c = Point3::from(p.center_world_m);
        let field = |name: &str| format!("lighthouses[{i}].{name}");
        if !c.coords.iter().all(|v| v.is_finite()) {
            return Err(DataError::field(
                path,
                line_of_nth(text, "\"center_world_m\"", i),
                field("center_world_m"),
                &format!("{:?}", p.center_world_m),
                "not finite",
            ));
        }
        let off = (r * r.transpose() - Matrix3::identity()).amax();
        let det = r.determinant();
        if !(off <= ROTATION_TOLERANCE && (det - 1.0).abs() <= ROTATION_TOLERANCE) {
            return Err(DataError::field(
                path,
                line_of_nth(text, "\"rotation_world_to_lighthouse\"", i),
                field("rotation_world_to_lighthouse"),
                &format!("{:?}", p.rotation_world_to_lighthouse),
                format!("not a rotation (max |R Rt - I| = {off:.2e}, det = {det:.6})"),
            ));
        }
        if let Some(noise) = &p.angle_noise
            && !noise.is_valid()
        {
            return Err(DataError::field(
                path,
                line_of_nth(text, "\"angle_noise\"", 0),
                field("angle_noise"),
                &format!("{noise:?}"),
                "every standard deviation must be finite and > 0",
            ));
        }
        out.push(NamedPose {
            name: p.name,
            rotation_world_to_lighthouse: r,
            center_world_m: c,
            angle_noise: p.angle_noise,
        });
    }
    Ok(PosesFile {
        frame: raw.frame,
        projection: raw.projection,
        world_frame: raw.world_frame,
        lighthouses: out,
    })
}

/// 1-based line of the n-th (0-based) occurrence of `needle`, or 0 when there is none.
fn line_of_nth(text: &str, needle: &str, n: usize) -> usize {
    text.match_indices(needle)
        .nth(n)
        .map_or(0, |(at, _)| text[..at].matches('\n').count() + 1)
}

/// Serialises poses in the pose-file format (pretty JSON, default frame and projection text).
pub fn poses_to_json(poses: &[NamedPose]) -> String {
    poses_file_to_json(&PosesFile {
        frame: Some(DEFAULT_FRAME.to_string()),
        projection: Some(DEFAULT_PROJECTION.to_string()),
        world_frame: None,
        lighthouses: poses.to_vec(),
    })
}

/// Serialises a whole pose file (pretty JSON), its descriptions and `world_frame` as given.
pub fn poses_file_to_json(file: &PosesFile) -> String {
    let raw = RawFile {
        frame: file.frame.clone(),
        projection: file.projection.clone(),
        world_frame: file.world_frame.clone(),
        lighthouses: file
            .lighthouses
            .iter()
            .map(|p| RawPose {
                name: p.name.clone(),
                rotation_world_to_lighthouse: std::array::from_fn(|row| {
                    std::array::from_fn(|col| p.rotation_world_to_lighthouse[(row, col)])
                }),
                center_world_m: [p.center_world_m.x, p.center_world_m.y, p.center_world_m.z],
                angle_noise: p.angle_noise,
            })
            .collect(),
    };
    // Serialising plain structs of f64 cannot fail except for non-finite numbers, which
    // serde_json writes as null; the reader then rejects the file, so say so here.
    let mut s = serde_json::to_string_pretty(&raw).unwrap_or_default();
    s.push('\n');
    s
}

/// Writes poses to a pose file readable by [`read_poses`]. Non-finite numbers are refused.
pub fn write_poses(path: impl AsRef<Path>, poses: &[NamedPose]) -> Result<()> {
    write_poses_file(
        path,
        &PosesFile {
            frame: Some(DEFAULT_FRAME.to_string()),
            projection: Some(DEFAULT_PROJECTION.to_string()),
            world_frame: None,
            lighthouses: poses.to_vec(),
        },
    )
}

/// Writes a whole pose file readable by [`read_poses_file`] (non-finite numbers are refused),
/// through a temporary file beside it renamed over it: a reader never sees half a file.
pub fn write_poses_file(path: impl AsRef<Path>, file: &PosesFile) -> Result<()> {
    let path = path.as_ref();
    for (i, p) in file.lighthouses.iter().enumerate() {
        let finite = p.rotation_world_to_lighthouse.iter().all(|v| v.is_finite())
            && p.center_world_m.coords.iter().all(|v| v.is_finite());
        if !finite {
            return Err(DataError::field(
                path,
                0,
                format!("lighthouses[{i}]"),
                &p.name,
                "pose has non-finite numbers",
            ));
        }
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    std::fs::write(&tmp, poses_file_to_json(file)).map_err(|e| DataError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| DataError::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Take 5's lighthouse A in a compact layout of the format: a row of R per line, no
    /// `projection` (the numbers written back from [`take5_file`] as they are in the file).
    fn sample() -> String {
        let a = &take5_file().lighthouses[0];
        let (r, c) = (&a.rotation_world_to_lighthouse, &a.center_world_m);
        let row = |i: usize| format!("[{:?}, {:?}, {:?}]", r[(i, 0)], r[(i, 1)], r[(i, 2)]);
        format!(
            r#"{{
 "frame": "OptiTrack world frame, metres",
 "lighthouses": [
  {{
   "name": "A",
   "rotation_world_to_lighthouse": [{},
    {},
    {}],
   "center_world_m": [{:?}, {:?}, {:?}]
  }}
 ]
}}"#,
            row(0),
            row(1),
            row(2),
            c.x,
            c.y,
            c.z
        )
    }

    /// A number of take 5's pose file as the JSON text has it (without this crate's reader).
    fn raw_take5(pointer: &str) -> f64 {
        let v: serde_json::Value = serde_json::from_str(TAKE5_JSON).unwrap();
        v.pointer(pointer)
            .and_then(serde_json::Value::as_f64)
            .unwrap()
    }

    #[test]
    fn reads_rows_as_rows_and_round_trips() {
        let f = parse_poses(&sample(), Path::new("p.json")).unwrap();
        assert_eq!(f.frame.as_deref(), Some("OptiTrack world frame, metres"));
        assert_eq!(f.projection, None);
        let p = &f.lighthouses[0];
        assert_eq!(p.name, "A");
        // Row-major in the file: R[0][1] is the first row's second element.
        let rows = "/lighthouses/0/rotation_world_to_lighthouse";
        assert_eq!(
            p.rotation_world_to_lighthouse[(0, 1)],
            raw_take5(&format!("{rows}/0/1"))
        );
        assert_eq!(
            p.rotation_world_to_lighthouse[(1, 0)],
            raw_take5(&format!("{rows}/1/0"))
        );
        assert_ne!(
            p.rotation_world_to_lighthouse[(0, 1)],
            p.rotation_world_to_lighthouse[(1, 0)]
        );
        assert_eq!(
            p.center_world_m.z,
            raw_take5("/lighthouses/0/center_world_m/2")
        );
        let text = poses_to_json(&f.lighthouses);
        let back = parse_poses(&text, Path::new("q.json")).unwrap();
        assert_eq!(back.lighthouses, f.lighthouses);
        assert_eq!(back.projection.as_deref(), Some(DEFAULT_PROJECTION));
    }

    #[test]
    fn rejects_non_rotations_naming_the_field_and_line() {
        let elt = format!(
            "{:?}",
            take5_file().lighthouses[0].rotation_world_to_lighthouse[(1, 1)]
        );
        let bad = sample().replace(&elt, "0.5");
        assert_ne!(bad, sample());
        let e = parse_poses(&bad, Path::new("p.json")).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("p.json:6: field `lighthouses[0].rotation_world_to_lighthouse`"),
            "{msg}"
        );
        let e = parse_poses(
            &sample().replace("\"name\"", "\"nom\""),
            Path::new("p.json"),
        )
        .unwrap_err();
        assert!(matches!(e, DataError::Json { .. }), "{e}");
        assert!(e.to_string().contains("name"), "{e}");
        let e = parse_poses(r#"{"lighthouses": []}"#, Path::new("p.json")).unwrap_err();
        assert!(e.to_string().contains("no lighthouse"), "{e}");
    }

    /// Issue 14: the optional `angle_noise` round-trips, is absent from files without it (old
    /// files load), is refused when not a positive figure, survives a world-frame change, and
    /// reaches the trackers as `angle_noise_deg`.
    #[test]
    fn angle_noise_is_optional_checked_and_kept() {
        let mut f = take5_file();
        assert!(f.lighthouses.iter().all(|p| p.angle_noise.is_none()));
        assert_eq!(f.angle_noise_deg(), vec![None, None]);
        let noise = AngleNoise {
            residual_std_deg: [0.36, 0.27],
            jitter_std_deg: [0.05, 0.04],
            samples: [400, 380],
        };
        f.lighthouses[1].angle_noise = Some(noise);
        let text = poses_file_to_json(&f);
        assert!(text.contains("\"angle_noise\""), "{text}");
        let back = parse_poses(&text, Path::new("q.json")).unwrap();
        assert_eq!(back.lighthouses, f.lighthouses);
        assert_eq!(back.angle_noise_deg(), vec![None, Some([0.36, 0.27])]);
        let bad = text.replace("0.27", "-0.27");
        let e = parse_poses(&bad, Path::new("q.json")).unwrap_err();
        assert!(e.to_string().contains("angle_noise"), "{e}");
        let moved = back
            .reframed(
                &RigidTransform::new(Matrix3::identity(), Vector3::new(1.0, 0.0, 0.0)).unwrap(),
                FrameChange {
                    method: FrameMethod::Transform,
                    points_m: None,
                    note: None,
                    applied_utc: "2026-12-24T00:00:00Z".into(),
                },
            )
            .unwrap();
        assert_eq!(moved.lighthouses[1].angle_noise, Some(noise));
    }

    #[test]
    fn converts_to_and_from_geometry() {
        let f = parse_poses(&sample(), Path::new("p.json")).unwrap();
        let g = f.lighthouses[0].to_geometry().unwrap();
        assert_eq!(g.center_world_m(), &f.lighthouses[0].center_world_m);
        // The lighthouse's own centre projects to the lighthouse origin.
        let origin = g.to_lighthouse(&f.lighthouses[0].center_world_m).0;
        assert!(origin.norm() < 1e-12);
        assert_eq!(NamedPose::from_geometry("A", &g), f.lighthouses[0]);
    }

    #[test]
    fn take5_is_the_testdata_file() {
        let f = take5_file();
        let names: Vec<_> = f.lighthouses.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names, ["A", "B"]);
        assert_eq!(f.projection.as_deref(), Some(DEFAULT_PROJECTION));
        let poses = take5();
        assert_eq!(poses.len(), 2);
        for (pose, named) in poses.iter().zip(&f.lighthouses) {
            assert_eq!(NamedPose::from_geometry(&named.name, pose), *named);
        }
        assert_eq!(
            poses[1].center_world_m().x,
            raw_take5("/lighthouses/1/center_world_m/0")
        );
    }

    fn change(method: FrameMethod) -> FrameChange {
        FrameChange {
            method,
            points_m: None,
            note: Some("test".into()),
            applied_utc: "2026-12-17T11:00:00Z".into(),
        }
    }

    #[test]
    fn a_reframed_file_records_the_change_and_reads_back() {
        let old = parse_poses(&sample(), Path::new("p.json")).unwrap();
        // files written before the field load without it
        assert_eq!(old.world_frame, None);
        let shift = RigidTransform::new(
            nalgebra::Rotation3::from_euler_angles(0.0, 0.0, 0.5).into_inner(),
            Vector3::new(1.0, 2.0, 3.0),
        )
        .unwrap();
        let once = old
            .reframed(&shift, change(FrameMethod::Transform))
            .unwrap();
        let moved = &once.lighthouses[0];
        let want = shift.apply_to_point(&old.lighthouses[0].center_world_m);
        assert!((moved.center_world_m - want).norm() < 1e-12);
        let text = poses_file_to_json(&once);
        assert!(text.contains("\"world_frame\""), "{text}");
        assert!(text.contains("\"method\": \"transform\""), "{text}");
        let back = parse_poses(&text, Path::new("q.json")).unwrap();
        assert_eq!(back, once);
        // a second change composes with the first in `from_original`
        let twice = back
            .reframed(&shift, change(FrameMethod::Measured))
            .unwrap();
        let record = twice.world_frame.as_ref().unwrap();
        let total = record.from_original.to_rigid().unwrap();
        let p = old.lighthouses[0].center_world_m;
        let via = shift.apply_to_point(&shift.apply_to_point(&p));
        assert!((total.apply_to_point(&p) - via).norm() < 1e-12);
        assert_eq!(record.transform, FrameTransform::from_rigid(&shift));
    }

    #[test]
    fn write_then_read() {
        let f = parse_poses(&sample(), Path::new("p.json")).unwrap();
        let dir = std::env::temp_dir().join(format!("lh-data-poses-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("poses.json");
        write_poses(&path, &f.lighthouses).unwrap();
        assert_eq!(read_poses(&path).unwrap(), f.lighthouses);
        let mut nan = f.lighthouses.clone();
        nan[0].center_world_m.x = f64::NAN;
        assert!(write_poses(&path, &nan).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }
}
