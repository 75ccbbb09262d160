//! The JSON action form: one `std_msgs/msg/String` per phase of an action, its field names from
//! `[ingest.ros2.json]`, turned into the store's action through the table calibration.

use ropeline_schemas::{Action, CameraCalibration, PixelPoint, Source, TablePoint};
use serde_json::Value;

use super::config::JsonFields;

/// Which moment of an action a message marks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    Start,
    Done,
    /// The world was reset: the episode ends here.
    Reset,
}

/// Where the action moves the rope: a pick and a place pixel, or a pick and a drag on the table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Motion {
    Place {
        pick: PixelPoint,
        place: PixelPoint,
    },
    Drag {
        pick: PixelPoint,
        theta: f64,
        length_m: f64,
    },
    /// Pick and place on the table, metres in the table frame (the PoseArray form).
    Table {
        pick: TablePoint,
        place: TablePoint,
    },
}

impl Motion {
    /// The store's action: the place pixel becomes a direction and a length on the table through
    /// the calibration.
    pub fn to_action(&self, calibration: &CameraCalibration) -> Result<Action, ropeline_schemas::ActionError> {
        let image = calibration.image;
        match *self {
            Motion::Place { pick, place } => {
                let (a, b) = (calibration.to_table(pick), calibration.to_table(place));
                let theta = Action::wrap_theta((b.y - a.y).atan2(b.x - a.x));
                Action::new(image, pick, theta, a.distance(b))
            }
            Motion::Drag { pick, theta, length_m } => Action::new(image, pick, theta, length_m),
            Motion::Table { pick, place } => {
                let theta = Action::wrap_theta((place.y - pick.y).atan2(place.x - pick.x));
                Action::new(image, calibration.to_pixel(pick), theta, pick.distance(place))
            }
        }
    }
}

/// One action message.
#[derive(Debug, Clone, PartialEq)]
pub struct ActionMsg {
    pub id: Option<u64>,
    pub phase: Phase,
    pub stamp_ns: Option<i64>,
    pub motion: Option<Motion>,
    pub source: Option<Source>,
}

/// The PoseArray form: two poses (pick, then place, metres in the table frame) start an action at
/// the message's `header.stamp`; an empty PoseArray marks the running action done.
pub fn from_poses(msg: &super::msgs::PoseArrayMsg) -> Result<ActionMsg, String> {
    let (phase, motion) = match msg.positions.as_slice() {
        [] => (Phase::Done, None),
        [pick, place] => (
            Phase::Start,
            Some(Motion::Table {
                pick: TablePoint::new(pick[0], pick[1]),
                place: TablePoint::new(place[0], place[1]),
            }),
        ),
        other => {
            return Err(format!(
                "holds {} poses: the PoseArray form is two poses (pick, place) to start an action, none to end it",
                other.len()
            ));
        }
    };
    Ok(ActionMsg {
        id: None,
        phase,
        stamp_ns: Some(msg.stamp_ns),
        motion,
        source: None,
    })
}

/// Parses one message; the error names the field and the key to set.
pub fn parse(text: &str, f: &JsonFields) -> Result<ActionMsg, String> {
    let value: Value = serde_json::from_str(text).map_err(|e| format!("is not JSON ({e})"))?;
    let obj = value
        .as_object()
        .ok_or_else(|| "is not a JSON object: the JSON action form is one object per phase".to_string())?;
    let phase_value = obj.get(&f.phase).and_then(Value::as_str).ok_or_else(|| {
        format!(
            "has no string field {:?} (the phase): set [ingest.ros2.json] phase to the field your robot names it",
            f.phase
        )
    })?;
    let phase = if phase_value == f.start {
        Phase::Start
    } else if phase_value == f.done {
        Phase::Done
    } else if phase_value == f.reset {
        Phase::Reset
    } else {
        return Err(format!(
            "has phase {phase_value:?}, none of start {:?}, done {:?}, reset {:?}: set [ingest.ros2.json] start, done and reset to your robot's values",
            f.start, f.done, f.reset
        ));
    };
    let id = match obj.get(&f.id) {
        None | Some(Value::Null) => None,
        Some(v) => Some(
            v.as_u64()
                .ok_or_else(|| format!("field {:?} (the action id) is {v}, not a non-negative integer", f.id))?,
        ),
    };
    let stamp_ns = match obj.get(&f.stamp) {
        None | Some(Value::Null) => None,
        Some(v) => Some(
            v.as_i64()
                .filter(|s| *s >= 0)
                .ok_or_else(|| format!("field {:?} (the stamp) is {v}, not integer nanoseconds", f.stamp))?,
        ),
    };
    let source = match obj.get(&f.source).and_then(Value::as_str) {
        None => None,
        Some(s) => {
            Some(Source::parse(s).ok_or_else(|| format!("field {:?} is {s:?}, not random, active or demo", f.source))?)
        }
    };
    Ok(ActionMsg {
        id,
        phase,
        stamp_ns,
        motion: motion(obj, f)?,
        source,
    })
}

fn point(obj: &serde_json::Map<String, Value>, key: &str) -> Result<Option<PixelPoint>, String> {
    let Some(v) = obj.get(key) else { return Ok(None) };
    let xy = match v {
        Value::Array(a) if a.len() == 2 => (a[0].as_f64(), a[1].as_f64()),
        Value::Object(o) => (o.get("x").and_then(Value::as_f64), o.get("y").and_then(Value::as_f64)),
        _ => (None, None),
    };
    match xy {
        (Some(x), Some(y)) => Ok(Some(PixelPoint::new(x, y))),
        _ => Err(format!(
            "field {key:?} is {v}, not a pixel [x, y] or {{\"x\": .., \"y\": ..}}"
        )),
    }
}

fn number(obj: &serde_json::Map<String, Value>, key: &str) -> Result<Option<f64>, String> {
    match obj.get(key) {
        None => Ok(None),
        Some(v) => v
            .as_f64()
            .map(Some)
            .ok_or_else(|| format!("field {key:?} is {v}, not a number")),
    }
}

fn motion(obj: &serde_json::Map<String, Value>, f: &JsonFields) -> Result<Option<Motion>, String> {
    let Some(pick) = point(obj, &f.pick)? else {
        return Ok(None);
    };
    if let Some(place) = point(obj, &f.place)? {
        return Ok(Some(Motion::Place { pick, place }));
    }
    match (number(obj, &f.theta)?, number(obj, &f.length)?) {
        (Some(theta), Some(length_m)) => Ok(Some(Motion::Drag { pick, theta, length_m })),
        _ => Err(format!(
            "has a pick ({:?}) but neither a place ({:?}) nor a direction and length ({:?}, {:?}): set [ingest.ros2.json] place, or theta and length",
            f.pick, f.place, f.theta, f.length
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ropeline_schemas::ImageSize;

    #[test]
    fn start_and_done_with_the_default_fields() {
        let f = JsonFields::default();
        let start = parse(
            r#"{"id":3,"phase":"start","pick":[10,20],"place":{"x":30,"y":20},"stamp_ns":5}"#,
            &f,
        )
        .unwrap();
        assert_eq!(start.phase, Phase::Start);
        assert_eq!(start.id, Some(3));
        assert_eq!(start.stamp_ns, Some(5));
        let done = parse(r#"{"id":3,"phase":"done"}"#, &f).unwrap();
        assert_eq!((done.phase, done.motion, done.stamp_ns), (Phase::Done, None, None));
    }

    #[test]
    fn renamed_fields_and_a_drag() {
        let f = JsonFields {
            phase: "state".into(),
            start: "begin".into(),
            pick: "grasp_px".into(),
            ..JsonFields::default()
        };
        let m = parse(r#"{"state":"begin","grasp_px":[1,2],"theta":1.5,"length":0.05}"#, &f).unwrap();
        assert_eq!(
            m.motion,
            Some(Motion::Drag {
                pick: PixelPoint::new(1.0, 2.0),
                theta: 1.5,
                length_m: 0.05
            })
        );
        let e = parse(r#"{"phase":"start"}"#, &f).unwrap_err();
        assert!(e.contains("[ingest.ros2.json] phase"), "{e}");
        let e = parse(r#"{"state":"moving"}"#, &f).unwrap_err();
        assert!(e.contains("\"moving\""), "{e}");
    }

    #[test]
    fn a_place_pixel_becomes_direction_and_length_on_the_table() {
        let cal = CameraCalibration::top_down(ImageSize::new(100, 100), 1.0).unwrap();
        let m = Motion::Place {
            pick: PixelPoint::new(50.0, 50.0),
            place: PixelPoint::new(50.0, 40.0),
        };
        let a = m.to_action(&cal).unwrap();
        // Ten pixels up the image is 0.1 m along the table's +y.
        assert!((a.length_m() - 0.1).abs() < 1e-9);
        assert!((a.theta() - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    }
}
