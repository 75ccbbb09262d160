//! Shifts of a training pair and its action together.
//!
//! Why a shift keeps the physics true: the camera is orthographic and looks straight down on a
//! flat, uniformly coloured table, and the light is directional, so moving the whole scene (rope,
//! clamp and their shadows) across the table moves its image by the same pixels and changes
//! nothing else; the rope's dynamics do not depend on where on the table it lies. The action moves
//! with it: the pick by the same pixels, the direction and the length unchanged. That holds only
//! while everything that is not table stays inside the image, and the pixels that come into view
//! are table: a shift is refused when any pixel it would push out of either image is not the
//! table's colour. Rotations are not used: the light does not turn with the scene, so a rotated
//! image shows shadows the camera never sees.

use rand::RngExt;

use super::SpatialLabel;

/// A move by whole input pixels, right and down positive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shift {
    pub dx: i32,
    pub dy: i32,
}

/// A pair moved by a [`Shift`], and its label moved with it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShiftedPair {
    pub current: Vec<u8>,
    pub goal: Vec<u8>,
    pub label: SpatialLabel,
}

/// Largest difference per channel from the table's colour for a pixel still to count as table.
pub const TABLE_TOLERANCE: u8 = 12;

/// The most common colour of the image's border pixels: the table, in any scene the camera
/// frames with the rope inside it.
pub fn table_colour(image: &[u8], side: usize) -> [u8; 3] {
    let mut counts: std::collections::HashMap<[u8; 3], usize> = std::collections::HashMap::new();
    for y in 0..side {
        for x in 0..side {
            if x == 0 || y == 0 || x + 1 == side || y + 1 == side {
                let p = &image[(y * side + x) * 3..][..3];
                *counts.entry([p[0], p[1], p[2]]).or_default() += 1;
            }
        }
    }
    counts
        .into_iter()
        .max_by_key(|&(colour, n)| (n, colour))
        .map_or([0, 0, 0], |(c, _)| c)
}

fn is_table(p: &[u8], table: [u8; 3]) -> bool {
    p.iter().zip(table).all(|(&v, t)| v.abs_diff(t) <= TABLE_TOLERANCE)
}

/// `image` moved by `shift`, the pixels that come into view filled with `table`; `None` when a
/// pixel pushed out of view is not table.
fn shift_image(image: &[u8], side: usize, shift: Shift, table: [u8; 3]) -> Option<Vec<u8>> {
    let mut out = Vec::with_capacity(image.len());
    for _ in 0..side * side {
        out.extend_from_slice(&table);
    }
    for y in 0..side {
        for x in 0..side {
            let p = &image[(y * side + x) * 3..][..3];
            let (nx, ny) = (x as i64 + i64::from(shift.dx), y as i64 + i64::from(shift.dy));
            let inside = (0..side as i64).contains(&nx) && (0..side as i64).contains(&ny);
            if inside {
                out[(ny as usize * side + nx as usize) * 3..][..3].copy_from_slice(p);
            } else if !is_table(p, table) {
                return None;
            }
        }
    }
    Some(out)
}

/// The pair and its label moved by `shift`, or `None` where the shift would push part of the
/// scene out of view (see the module's documentation). Each image is filled with its own
/// table colour.
pub fn shift_pair(current: &[u8], goal: &[u8], side: usize, label: SpatialLabel, shift: Shift) -> Option<ShiftedPair> {
    let (px, py) = (
        i64::from(label.pick.0) + i64::from(shift.dx),
        i64::from(label.pick.1) + i64::from(shift.dy),
    );
    if !(0..side as i64).contains(&px) || !(0..side as i64).contains(&py) {
        return None;
    }
    let current = shift_image(current, side, shift, table_colour(current, side))?;
    let goal = shift_image(goal, side, shift, table_colour(goal, side))?;
    Some(ShiftedPair {
        current,
        goal,
        label: SpatialLabel {
            pick: (px as u16, py as u16),
            ..label
        },
    })
}

/// A shift of up to `max` pixels along each axis, uniformly drawn.
pub fn random_shift(rng: &mut impl RngExt, max: i32) -> Shift {
    Shift {
        dx: rng.random_range(-max..=max),
        dy: rng.random_range(-max..=max),
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    const SIDE: usize = 24;
    const TABLE: [u8; 3] = [40, 140, 60];

    /// A table with a rope-coloured bar and a clamp-coloured square inside the band `margin..`.
    fn scene(bar: (usize, usize, usize), clamp: (usize, usize)) -> Vec<u8> {
        let mut img: Vec<u8> = std::iter::repeat_n(TABLE, SIDE * SIDE).flatten().collect();
        let (row, x0, len) = bar;
        for x in x0..(x0 + len).min(SIDE) {
            img[(row * SIDE + x) * 3..][..3].copy_from_slice(&[200, 30, 25]);
        }
        for (dy, dx) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
            let (y, x) = (clamp.1 + dy, clamp.0 + dx);
            img[(y * SIDE + x) * 3..][..3].copy_from_slice(&[90, 90, 90]);
        }
        img
    }

    proptest! {
        /// The pixel under the moved pick is the pixel that was under the pick; moving back gives
        /// the pair again; the direction and length do not change.
        #[test]
        fn a_shift_moves_the_images_and_the_pick_together(
            row in 6usize..18, x0 in 6usize..10, len in 3usize..8, goal_row in 6usize..18,
            clamp in (6usize..16, 6usize..16), dx in -5i32..=5, dy in -5i32..=5,
            theta in 0u16..72, length in 0u16..10,
        ) {
            let current = scene((row, x0, len), clamp);
            let goal = scene((goal_row, x0, len), clamp);
            let label = SpatialLabel { pick: ((x0 + len / 2) as u16, row as u16), theta_bin: theta, length_bin: length };
            let moved = shift_pair(&current, &goal, SIDE, label, Shift { dx, dy }).expect("the scene stays inside");
            let at = |img: &[u8], (x, y): (u16, u16)| img[(usize::from(y) * SIDE + usize::from(x)) * 3..][..3].to_vec();
            prop_assert_eq!(at(&moved.current, moved.label.pick), at(&current, label.pick));
            prop_assert_eq!((moved.label.theta_bin, moved.label.length_bin), (theta, length));
            let back = shift_pair(&moved.current, &moved.goal, SIDE, moved.label, Shift { dx: -dx, dy: -dy }).unwrap();
            prop_assert_eq!(back.current, current);
            prop_assert_eq!(back.goal, goal);
            prop_assert_eq!(back.label, label);
        }

        /// A shift that would push the rope or the clamp out of view is refused.
        #[test]
        fn a_shift_that_loses_part_of_the_scene_is_refused(row in 2usize..22, extra in 1i32..4) {
            let current = scene((row, 1, 5), (12, 12));
            let label = SpatialLabel { pick: (3, row as u16), theta_bin: 0, length_bin: 0 };
            let out_of_view = Shift { dx: -1 - extra, dy: 0 };
            let refused = shift_pair(&current, &current, SIDE, label, out_of_view).is_none();
            prop_assert!(refused);
        }
    }

    #[test]
    fn the_table_colour_is_the_borders_commonest() {
        assert_eq!(table_colour(&scene((10, 0, 8), (12, 12)), SIDE), TABLE);
    }
}
