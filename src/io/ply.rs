//! PLY point clouds of depth maps (ASCII, for MeshLab and CloudCompare): every valid pixel as a
//! grey point in the camera's optical frame (metres), plus marker points in colour (the detected
//! and the predicted ball centres, each drawn as a small cross of points so it is visible).

use crate::depth::DepthMap;
use crate::robot::Intrinsics;
use nalgebra::Vector3;
use std::fmt::Write as _;

/// A coloured marker: a point and its RGB colour.
pub type Marker = (Vector3<f64>, [u8; 3]);

/// The PLY text of `map` seen by camera `k` with `markers` (each a 3-axis cross of 2 cm arms).
pub fn to_ply(map: &DepthMap, k: &Intrinsics, markers: &[Marker]) -> String {
    let mut pts: Vec<(Vector3<f64>, [u8; 3])> = Vec::new();
    for v in 0..map.height {
        for u in 0..map.width {
            if let Some(p) = map.point(k, u, v) {
                pts.push((p, [160, 160, 160]));
            }
        }
    }
    for (c, col) in markers {
        if !c.iter().all(|x| x.is_finite()) {
            continue;
        }
        for axis in [Vector3::x(), Vector3::y(), Vector3::z()] {
            for s in -10..=10 {
                pts.push((c + axis * (s as f64 * 0.001), *col));
            }
        }
    }
    let mut s = String::with_capacity(pts.len() * 40 + 200);
    let _ = write!(
        s,
        "ply\nformat ascii 1.0\ncomment handeye depth map, camera optical frame (OpenCV), metres\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n",
        pts.len()
    );
    for (p, c) in &pts {
        let _ = writeln!(
            s,
            "{:.5} {:.5} {:.5} {} {} {}",
            p.x, p.y, p.z, c[0], c[1], c[2]
        );
    }
    s
}

/// Writes `DIR/ID.ply` for every pose of `ds` with a readable depth image: its point cloud with
/// the detected centre (red, from `det`) and the one `params` predicts (blue) marked. Returns how
/// many files it wrote. No camera in the dataset is an error.
pub fn write_clouds(
    ds: &super::Dataset,
    det: &super::DetectionsFile,
    robot: &crate::robot::Robot,
    params: &crate::robot::Params,
    dir: &std::path::Path,
) -> Result<usize, super::IoError> {
    let k = ds
        .index
        .camera
        .as_ref()
        .map(|c| c.stereo().intrinsics)
        .ok_or_else(|| {
            super::IoError::field(
                &ds.dir.join("dataset.json"),
                "camera".into(),
                "missing: a point cloud needs the camera intrinsics".into(),
            )
        })?;
    std::fs::create_dir_all(dir)
        .map_err(|e| super::IoError::new(dir, format!("cannot create: {e}")))?;
    let mut n = 0;
    for (p, d) in ds.index.poses.iter().zip(&det.poses) {
        let Some(rel) = p.depth_png.as_ref().or(p.depth_tiff.as_ref()) else {
            continue;
        };
        let Ok(map) = super::read_depth(&ds.path_of(rel)) else {
            continue;
        };
        let (qa, qh) = ds.joints_si(p, robot);
        let mut markers = Vec::new();
        if let Some(c) = d.center_m {
            markers.push((nalgebra::Vector3::from(c), [230, 40, 40]));
        }
        if let Ok(pred) = robot.rig.fixture_in_eye(params, &qa, &qh) {
            markers.push((pred, [40, 90, 230]));
        }
        let file = dir.join(format!("{}.ply", p.id));
        super::write_atomic(&file, to_ply(&map, &k, &markers).as_bytes())?;
        n += 1;
    }
    Ok(n)
}
