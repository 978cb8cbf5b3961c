//! The hole's geometry: a ring of cuboid wall segments around a regular polygon whose inscribed
//! circle is the bore, over a closed bottom plate, with a square face around the mouth, in the
//! hole frame (origin at the centre of the mouth, z along the bore's axis pointing out of it).

use crate::params::HoleParams;
use rapier3d::math::{Pose, Rotation, Vector};
use rapier3d::prelude::SharedShape;
use std::f64::consts::PI;

/// Thickness of the face around the mouth, m.
const FACE_THICKNESS: f64 = 0.01;

/// The shapes of a hole for a peg of `peg_radius`, each with its pose in the hole frame.
///
/// Segment k's inner face is the polygon's side at angle `2πk/n`, at the bore radius from the
/// axis. Each segment is as wide as the polygon's side at the wall's outer face, so neighbours
/// overlap inside the wall and leave no gap a peg could catch on.
pub(crate) fn shapes(peg_radius: f64, hole: &HoleParams) -> Vec<(Pose, SharedShape)> {
    let r = hole.bore_radius(peg_radius);
    let n = hole.segments;
    let half_width = (r + hole.wall) * (PI / n as f64).tan();
    let wall = SharedShape::cuboid(
        (0.5 * hole.wall) as f32,
        half_width as f32,
        (0.5 * hole.depth) as f32,
    );
    let mut out = Vec::with_capacity(n + 5);
    for k in 0..n {
        let angle = 2.0 * PI * k as f64 / n as f64;
        let centre = r + 0.5 * hole.wall;
        let pose = Pose::from_parts(
            Vector::new(
                (centre * angle.cos()) as f32,
                (centre * angle.sin()) as f32,
                (-0.5 * hole.depth) as f32,
            ),
            Rotation::from_rotation_z(angle as f32),
        );
        out.push((pose, wall.clone()));
    }
    let outer = (r + hole.wall) as f32;
    // The face: four plates level with the mouth, from just inside the wall's outer side
    // (overlapping it, so no gap opens at the polygon's corners) out to `hole.face`.
    let inner = r + 0.5 * hole.wall;
    let (half_t, z) = (0.5 * FACE_THICKNESS, -0.5 * FACE_THICKNESS);
    let half_long = hole.face;
    let half_short = 0.5 * (hole.face - inner);
    let centre = 0.5 * (hole.face + inner);
    for (x, y, hx, hy) in [
        (centre, 0.0, half_short, half_long),
        (-centre, 0.0, half_short, half_long),
        (0.0, centre, inner, half_short),
        (0.0, -centre, inner, half_short),
    ] {
        out.push((
            Pose::from_translation(Vector::new(x as f32, y as f32, z as f32)),
            SharedShape::cuboid(hx as f32, hy as f32, half_t as f32),
        ));
    }
    out.push((
        Pose::from_translation(Vector::new(
            0.0,
            0.0,
            (-hole.depth - 0.5 * hole.bottom) as f32,
        )),
        SharedShape::cuboid(outer, outer, (0.5 * hole.bottom) as f32),
    ));
    out
}
