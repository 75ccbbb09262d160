//! Camera calibration: the mapping between pixels in the camera image and metres on the table.
//!
//! A camera looking at a plane maps it to the image by a homography, whatever its pose, so the
//! calibration is a 3×3 matrix (table → image) and its inverse. The simulator's top-down camera is the
//! special case of a pure scale and offset; a real robot's calibration is any homography.

use serde::{Deserialize, Serialize};

use crate::geometry::{ImageSize, PixelPoint, TablePoint};

/// Version of the calibration record, stored with every log and snapshot that carries one.
pub const CALIBRATION_VERSION: u32 = 1;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CalibrationError {
    #[error("camera calibration homography is singular (determinant {0:e}); recalibrate the camera")]
    Singular(f64),
    #[error("camera calibration has a non-finite entry; recalibrate the camera")]
    NonFinite,
    #[error("table extent must be positive and finite, got {0} m")]
    BadExtent(f64),
}

/// Maps table metres to image pixels and back.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraCalibration {
    pub image: ImageSize,
    /// Row-major homography taking homogeneous table coordinates `(x, y, 1)` in metres to
    /// homogeneous pixel coordinates.
    pub table_to_image: [[f64; 3]; 3],
    image_to_table: [[f64; 3]; 3],
}

impl CameraCalibration {
    /// A camera looking straight down at the table, centred on the table frame's origin, whose
    /// image's width spans `table_width_m` metres (square pixels).
    pub fn top_down(image: ImageSize, table_width_m: f64) -> Result<Self, CalibrationError> {
        if !(table_width_m.is_finite() && table_width_m > 0.0) {
            return Err(CalibrationError::BadExtent(table_width_m));
        }
        let px_per_m = f64::from(image.width) / table_width_m;
        let cx = f64::from(image.width) / 2.0;
        let cy = f64::from(image.height) / 2.0;
        Self::from_homography(image, [[px_per_m, 0.0, cx], [0.0, -px_per_m, cy], [0.0, 0.0, 1.0]])
    }

    /// Any planar calibration, such as one estimated from a checkerboard on a real robot's table.
    pub fn from_homography(image: ImageSize, table_to_image: [[f64; 3]; 3]) -> Result<Self, CalibrationError> {
        if table_to_image.iter().flatten().any(|v| !v.is_finite()) {
            return Err(CalibrationError::NonFinite);
        }
        let image_to_table = invert3(&table_to_image)?;
        Ok(Self {
            image,
            table_to_image,
            image_to_table,
        })
    }

    pub fn to_pixel(&self, p: TablePoint) -> PixelPoint {
        let (x, y) = apply(&self.table_to_image, p.x, p.y);
        PixelPoint::new(x, y)
    }

    pub fn to_table(&self, p: PixelPoint) -> TablePoint {
        let (x, y) = apply(&self.image_to_table, p.x, p.y);
        TablePoint::new(x, y)
    }

    /// Approximate metres per pixel at the image centre (exact for a top-down camera).
    pub fn metres_per_pixel(&self) -> f64 {
        let c = PixelPoint::new(f64::from(self.image.width) / 2.0, f64::from(self.image.height) / 2.0);
        let a = self.to_table(c);
        let b = self.to_table(PixelPoint::new(c.x + 1.0, c.y));
        a.distance(b)
    }

    /// The table-frame extent the image covers, as (min corner, max corner) of its bounding box.
    pub fn table_bounds(&self) -> (TablePoint, TablePoint) {
        let (w, h) = (f64::from(self.image.width), f64::from(self.image.height));
        let corners = [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h)].map(|(x, y)| self.to_table(PixelPoint::new(x, y)));
        let min = TablePoint::new(
            corners.iter().map(|c| c.x).fold(f64::INFINITY, f64::min),
            corners.iter().map(|c| c.y).fold(f64::INFINITY, f64::min),
        );
        let max = TablePoint::new(
            corners.iter().map(|c| c.x).fold(f64::NEG_INFINITY, f64::max),
            corners.iter().map(|c| c.y).fold(f64::NEG_INFINITY, f64::max),
        );
        (min, max)
    }
}

fn apply(m: &[[f64; 3]; 3], x: f64, y: f64) -> (f64, f64) {
    let u = m[0][0] * x + m[0][1] * y + m[0][2];
    let v = m[1][0] * x + m[1][1] * y + m[1][2];
    let w = m[2][0] * x + m[2][1] * y + m[2][2];
    (u / w, v / w)
}

fn invert3(m: &[[f64; 3]; 3]) -> Result<[[f64; 3]; 3], CalibrationError> {
    let c = |r: usize, k: usize| m[r][k];
    let cof = [
        [
            c(1, 1) * c(2, 2) - c(1, 2) * c(2, 1),
            c(0, 2) * c(2, 1) - c(0, 1) * c(2, 2),
            c(0, 1) * c(1, 2) - c(0, 2) * c(1, 1),
        ],
        [
            c(1, 2) * c(2, 0) - c(1, 0) * c(2, 2),
            c(0, 0) * c(2, 2) - c(0, 2) * c(2, 0),
            c(0, 2) * c(1, 0) - c(0, 0) * c(1, 2),
        ],
        [
            c(1, 0) * c(2, 1) - c(1, 1) * c(2, 0),
            c(0, 1) * c(2, 0) - c(0, 0) * c(2, 1),
            c(0, 0) * c(1, 1) - c(0, 1) * c(1, 0),
        ],
    ];
    let det = c(0, 0) * cof[0][0] + c(0, 1) * cof[1][0] + c(0, 2) * cof[2][0];
    let scale = m.iter().flatten().map(|v| v.abs()).fold(0.0, f64::max).powi(3);
    if det.abs() <= 1e-12 * scale.max(f64::MIN_POSITIVE) {
        return Err(CalibrationError::Singular(det));
    }
    Ok(cof.map(|row| row.map(|v| v / det)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn top_down_round_trips_and_orients_axes() {
        let cal = CameraCalibration::top_down(ImageSize::new(240, 240), 0.8).unwrap();
        let centre = cal.to_pixel(TablePoint::new(0.0, 0.0));
        assert_eq!(centre, PixelPoint::new(120.0, 120.0));
        // +y on the table is up in the image.
        assert!(cal.to_pixel(TablePoint::new(0.0, 0.1)).y < 120.0);
        assert!(cal.to_pixel(TablePoint::new(0.1, 0.0)).x > 120.0);
        let p = TablePoint::new(0.123, -0.301);
        let back = cal.to_table(cal.to_pixel(p));
        assert!(back.distance(p) < 1e-12);
        assert!((cal.metres_per_pixel() - 0.8 / 240.0).abs() < 1e-12);
    }

    #[test]
    fn general_homography_round_trips() {
        let h = [[300.0, 12.0, 320.0], [-5.0, -290.0, 240.0], [0.01, 0.02, 1.0]];
        let cal = CameraCalibration::from_homography(ImageSize::new(640, 480), h).unwrap();
        for (x, y) in [(0.0, 0.0), (0.2, -0.1), (-0.3, 0.25)] {
            let p = TablePoint::new(x, y);
            assert!(cal.to_table(cal.to_pixel(p)).distance(p) < 1e-9);
        }
    }

    #[test]
    fn singular_and_bad_inputs_are_errors() {
        let z = [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]];
        assert!(matches!(
            CameraCalibration::from_homography(ImageSize::new(10, 10), z),
            Err(CalibrationError::Singular(_))
        ));
        assert_eq!(
            CameraCalibration::top_down(ImageSize::new(10, 10), -1.0),
            Err(CalibrationError::BadExtent(-1.0))
        );
        let n = [[f64::NAN, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        assert_eq!(
            CameraCalibration::from_homography(ImageSize::new(10, 10), n),
            Err(CalibrationError::NonFinite)
        );
    }
}
