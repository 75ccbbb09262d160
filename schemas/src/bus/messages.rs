//! The JSON messages of the bus (requests, results, state, events), each with its JSON Schema.

use serde::{Deserialize, Serialize};

use super::error::BusCodecError;
use crate::action::Action;
use crate::calibration::CameraCalibration;
use crate::geometry::{ImageSize, PixelPoint};
use crate::tables::Source;

// ---------------------------------------------------------------------------------------------
// JSON messages.
// ---------------------------------------------------------------------------------------------

/// MCAP schema encoding of the JSON messages.
pub const JSON_SCHEMA_ENCODING: &str = "jsonschema";
/// MCAP message encoding of the JSON messages.
pub const JSON_MESSAGE_ENCODING: &str = "json";

/// A JSON message on the bus, with its MCAP schema.
pub trait JsonMessage: Serialize + for<'de> Deserialize<'de> {
    /// MCAP schema name, e.g. `ropeline.ActionRequest`.
    const SCHEMA_NAME: &'static str;
    /// The JSON Schema (draft 2020-12) of the message, documenting every field.
    const JSON_SCHEMA: &'static str;

    fn to_json(&self) -> Vec<u8> {
        // Serialising these plain structs cannot fail: no maps with non-string keys, no I/O.
        serde_json::to_vec(self).unwrap_or_default()
    }

    fn from_json(buf: &[u8]) -> Result<Self, BusCodecError> {
        serde_json::from_slice(buf).map_err(|e| BusCodecError::Json {
            what: Self::SCHEMA_NAME,
            message: e.to_string(),
        })
    }
}

/// A request to run one pick-and-place. Units: pixels of the robot's camera image (see
/// [`PixelPoint`]), radians, metres on the table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionRequest {
    /// Chosen by the client, unique within its run; repeating an id of a completed action returns
    /// that action's result again without moving the robot (so a lost reply can be retried).
    pub action_id: u64,
    /// Pick point, camera-image pixels, x right, y down.
    pub pick: PixelPoint,
    /// Drag direction, radians in [0, 2π), counter-clockwise from the table's +x axis.
    pub theta_rad: f64,
    /// Drag length on the table, metres in [0.01, 0.15].
    pub length_m: f64,
    /// How the action was chosen.
    pub source: Source,
}

impl ActionRequest {
    pub fn from_action(action_id: u64, action: &Action, source: Source) -> Self {
        Self {
            action_id,
            pick: action.pick(),
            theta_rad: action.theta(),
            length_m: action.length_m(),
            source,
        }
    }

    /// Checks every field against the camera image the pick refers to.
    pub fn validate(&self, image: ImageSize) -> Result<Action, BusCodecError> {
        Action::new(image, self.pick, self.theta_rad, self.length_m).map_err(|source| BusCodecError::InvalidAction {
            action_id: self.action_id,
            source,
        })
    }
}

impl JsonMessage for ActionRequest {
    const SCHEMA_NAME: &'static str = "ropeline.ActionRequest";
    const JSON_SCHEMA: &'static str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ropeline.ActionRequest","description":"One pick-and-place: pick the rope at a camera pixel, lift 5 cm, move 5 cm above the drop point (pick displaced by length_m in direction theta_rad on the table), release.","type":"object","required":["action_id","pick","theta_rad","length_m","source"],"additionalProperties":false,"properties":{"action_id":{"type":"integer","minimum":0,"description":"Client-chosen id, unique in its run; repeating a completed id returns its result again."},"pick":{"type":"object","description":"Pick point in camera-image pixels: x right, y down, pixel (i,j) covers [i,i+1)x[j,j+1).","required":["x","y"],"properties":{"x":{"type":"number"},"y":{"type":"number"}}},"theta_rad":{"type":"number","minimum":0,"exclusiveMaximum":6.283185307179586,"description":"Drag direction, radians, counter-clockwise from the table frame's +x axis (image right)."},"length_m":{"type":"number","minimum":0.01,"maximum":0.15,"description":"Drag length on the table, metres."},"source":{"enum":["random","active","demo"],"description":"How the action was chosen."}}}"#;
}

/// What the robot reports for an action it accepted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionResult {
    pub action_id: u64,
    /// `true` if the primitive ran; `false` if the physics failed and the world was reset.
    pub ok: bool,
    /// Why it failed, when `ok` is false.
    pub error: Option<String>,
    /// Whether the gripper closed on the rope (a pick that misses the rope lifts nothing).
    pub grasped: bool,
    /// Index of the rope segment grasped, counted from the clamped end.
    pub grasped_segment: Option<u32>,
    /// Whether the rope came to rest before the settle timeout.
    pub settled: bool,
    /// Robot time the arm started moving, ns.
    pub started_at_ns: i64,
    /// Robot time the rope had settled (or the settle timeout ran out), ns.
    pub settled_at_ns: i64,
    /// Frame id of the frame published just before the action started.
    pub frame_before: u64,
    /// Frame id of the frame published just after the rope settled.
    pub frame_after: u64,
    /// Physics steps the action took.
    pub physics_steps: u64,
    /// Whether the rope slipped out of the gripper before the drop point (pulled taut against
    /// the clamp), so the rope did not go where the action asked. Logs written before the field
    /// existed lack it and read as `false`.
    #[serde(default)]
    pub slipped: bool,
}

impl JsonMessage for ActionResult {
    const SCHEMA_NAME: &'static str = "ropeline.ActionResult";
    const JSON_SCHEMA: &'static str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ropeline.ActionResult","description":"The robot's answer to an accepted ActionRequest.","type":"object","required":["action_id","ok","error","grasped","grasped_segment","settled","started_at_ns","settled_at_ns","frame_before","frame_after","physics_steps"],"additionalProperties":false,"properties":{"action_id":{"type":"integer","description":"The request's id."},"ok":{"type":"boolean","description":"True if the primitive ran; false if the physics failed and the robot reset the world."},"error":{"type":["string","null"],"description":"Why it failed, when ok is false."},"grasped":{"type":"boolean","description":"Whether the gripper closed on the rope."},"grasped_segment":{"type":["integer","null"],"description":"Rope segment grasped, counted from the clamped end."},"settled":{"type":"boolean","description":"Whether the rope came to rest before the settle timeout."},"started_at_ns":{"type":"integer","description":"Robot time the arm started moving, ns."},"settled_at_ns":{"type":"integer","description":"Robot time the rope settled (or the timeout ran out), ns."},"frame_before":{"type":"integer","description":"Frame id (camera sequence number) of the frame just before the action."},"frame_after":{"type":"integer","description":"Frame id of the frame just after the rope settled."},"physics_steps":{"type":"integer","description":"Physics steps the action took."},"slipped":{"type":"boolean","default":false,"description":"Whether the rope slipped out of the gripper before the drop point; absent (false) in logs written before the field existed."}}}"#;
}

/// A request to reset the rope: find the free end and pull the rope straight.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResetRequest {
    /// Client-chosen id, unique in its run.
    pub reset_id: u64,
    /// Why the client asks, e.g. `"every_50_actions"`, `"few_rope_pixels"`.
    pub reason: String,
    /// Simulator only: instead of pulling the rope straight, place it in this true state (a
    /// `ropeline_sim::RopeState` as JSON, opaque here), e.g. a demonstration's first state. A real
    /// robot refuses it with an `unavailable` error. Absent in an ordinary reset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rope_state: Option<serde_json::Value>,
}

impl JsonMessage for ResetRequest {
    const SCHEMA_NAME: &'static str = "ropeline.ResetRequest";
    const JSON_SCHEMA: &'static str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ropeline.ResetRequest","description":"Reset the rope: find its free end and pull it straight in a fixed direction.","type":"object","required":["reset_id","reason"],"additionalProperties":false,"properties":{"reset_id":{"type":"integer","minimum":0,"description":"Client-chosen id, unique in its run."},"reason":{"type":"string","description":"Why the client resets, e.g. every_50_actions or few_rope_pixels."},"rope_state":{"type":"object","description":"Simulator only: place the rope in this true state (a ropeline_sim RopeState) instead of pulling it straight; a real robot refuses it."}}}"#;
}

/// What the robot reports for a reset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResetResult {
    pub reset_id: u64,
    /// Robot time the reset started, ns.
    pub started_at_ns: i64,
    /// Robot time the rope had settled, ns.
    pub settled_at_ns: i64,
    /// Frame id of the frame just before the reset.
    pub frame_before: u64,
    /// Frame id of the frame just after it.
    pub frame_after: u64,
    pub physics_steps: u64,
}

impl JsonMessage for ResetResult {
    const SCHEMA_NAME: &'static str = "ropeline.ResetResult";
    const JSON_SCHEMA: &'static str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ropeline.ResetResult","description":"The robot's answer to a ResetRequest.","type":"object","required":["reset_id","started_at_ns","settled_at_ns","frame_before","frame_after","physics_steps"],"additionalProperties":false,"properties":{"reset_id":{"type":"integer"},"started_at_ns":{"type":"integer","description":"Robot time the reset started, ns."},"settled_at_ns":{"type":"integer","description":"Robot time the rope settled, ns."},"frame_before":{"type":"integer","description":"Frame id of the frame just before the reset."},"frame_after":{"type":"integer","description":"Frame id of the frame just after it."},"physics_steps":{"type":"integer"}}}"#;
}

/// The reply to `capture`: the frame the robot just published.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaptureResult {
    pub frame_id: u64,
    pub stamp_ns: i64,
}

impl JsonMessage for CaptureResult {
    const SCHEMA_NAME: &'static str = "ropeline.CaptureResult";
    const JSON_SCHEMA: &'static str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ropeline.CaptureResult","type":"object","required":["frame_id","stamp_ns"],"properties":{"frame_id":{"type":"integer","description":"Frame id of the frame just published."},"stamp_ns":{"type":"integer","description":"Its robot time, ns."}}}"#;
}

/// Gripper pose in the table frame (see [`TablePoint`](crate::geometry::TablePoint)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripperPose {
    /// Metres, table frame.
    pub x_m: f64,
    pub y_m: f64,
    /// Height above the table, metres.
    pub z_m: f64,
    /// Whether the gripper's fingers are closed.
    pub closed: bool,
}

/// The robot's state, published at the state rate of robot time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotState {
    /// Robot time, ns.
    pub stamp_ns: i64,
    pub gripper: GripperPose,
    /// The action (or reset, as `reset:<id>`) in progress, if any.
    pub busy_with: Option<String>,
}

impl JsonMessage for RobotState {
    const SCHEMA_NAME: &'static str = "ropeline.RobotState";
    const JSON_SCHEMA: &'static str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ropeline.RobotState","description":"Robot state, published at the state rate of robot time.","type":"object","required":["stamp_ns","gripper","busy_with"],"additionalProperties":false,"properties":{"stamp_ns":{"type":"integer","description":"Robot time, ns."},"gripper":{"type":"object","required":["x_m","y_m","z_m","closed"],"properties":{"x_m":{"type":"number","description":"Table frame x, metres (image right)."},"y_m":{"type":"number","description":"Table frame y, metres (image up)."},"z_m":{"type":"number","description":"Height above the table, metres."},"closed":{"type":"boolean","description":"Whether the fingers are closed."}}},"busy_with":{"type":["string","null"],"description":"action:<id> or reset:<id> in progress, or null when idle."}}}"#;
}

/// Something that happened on the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum EventKind {
    NodeStarted,
    ActionStarted {
        action_id: u64,
    },
    ActionFinished {
        action_id: u64,
        ok: bool,
    },
    ResetStarted {
        reset_id: u64,
    },
    ResetFinished {
        reset_id: u64,
    },
    /// The physics went unstable; `recovered` says whether the world reset itself successfully.
    PhysicsUnstable {
        reason: String,
        recovered: bool,
    },
    /// A request was refused (bad payload or values); the node keeps serving.
    RequestRejected {
        key: String,
        message: String,
    },
}

/// An event on the robot, with its robot time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotEvent {
    pub stamp_ns: i64,
    pub event: EventKind,
}

impl JsonMessage for RobotEvent {
    const SCHEMA_NAME: &'static str = "ropeline.RobotEvent";
    const JSON_SCHEMA: &'static str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ropeline.RobotEvent","type":"object","required":["stamp_ns","event"],"properties":{"stamp_ns":{"type":"integer","description":"Robot time, ns."},"event":{"type":"object","required":["kind"],"description":"kind is one of node_started, action_started {action_id}, action_finished {action_id, ok}, reset_started {reset_id}, reset_finished {reset_id}, physics_unstable {reason, recovered}, request_rejected {key, message}.","properties":{"kind":{"enum":["node_started","action_started","action_finished","reset_started","reset_finished","physics_unstable","request_rejected"]}}}}}"#;
}

/// An error reply from a queryable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BusError {
    /// `malformed` (payload not the expected JSON), `invalid` (values out of range), `too_large`
    /// (a payload over the node's limit), `busy` (the node's queue is full: retry), `unavailable`
    /// (the robot cannot do this), or `internal` (a fault of the node's own).
    pub kind: String,
    /// What was wrong and what to do.
    pub message: String,
}

impl JsonMessage for BusError {
    const SCHEMA_NAME: &'static str = "ropeline.BusError";
    const JSON_SCHEMA: &'static str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ropeline.BusError","type":"object","required":["kind","message"],"properties":{"kind":{"enum":["malformed","invalid","too_large","busy","unavailable","internal"]},"message":{"type":"string"}}}"#;
}

/// What a robot is: answered by `info`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotInfo {
    pub bus_version: u32,
    pub robot: String,
    /// Changes every time the node starts (so clients notice a restart).
    pub session: u64,
    pub calibration: CameraCalibration,
    /// Rope preset name (`red`, `white_jute`, `black_cotton`) or a description of a real rope.
    pub rope: String,
    /// Table preset name (`green`, `white`).
    pub table: String,
    pub seed: u64,
    pub frame_rate_hz: f64,
    pub state_rate_hz: f64,
    pub software_version: String,
    /// The robot's clock now, ns.
    pub robot_time_ns: i64,
}

impl JsonMessage for RobotInfo {
    const SCHEMA_NAME: &'static str = "ropeline.RobotInfo";
    const JSON_SCHEMA: &'static str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ropeline.RobotInfo","type":"object","required":["bus_version","robot","session","calibration","rope","table","seed","frame_rate_hz","state_rate_hz","software_version","robot_time_ns"]}"#;
}

/// An action for the collector to run, published on `collector/actions` by e.g. the active-round job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionProposal {
    /// Pick point, camera-image pixels.
    pub pick: PixelPoint,
    /// Radians in [0, 2π).
    pub theta_rad: f64,
    /// Metres in [0.01, 0.15].
    pub length_m: f64,
    pub source: Source,
}

impl JsonMessage for ActionProposal {
    const SCHEMA_NAME: &'static str = "ropeline.ActionProposal";
    const JSON_SCHEMA: &'static str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ropeline.ActionProposal","type":"object","required":["pick","theta_rad","length_m","source"],"properties":{"pick":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"}}},"theta_rad":{"type":"number"},"length_m":{"type":"number"},"source":{"enum":["random","active","demo"]}}}"#;
}

/// Something the collector noticed (robot silent, robot back, file rotated).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CollectorEvent {
    /// The collector's log time of the event, ns (robot time plus the restart offset).
    pub stamp_ns: i64,
    /// `robot_silent`, `robot_back`, `robot_restarted`, `action_retried`, `action_dropped`,
    /// `frame_missing`.
    pub kind: String,
    /// The action concerned, if any.
    pub action_id: Option<u64>,
    pub message: String,
}

impl JsonMessage for CollectorEvent {
    const SCHEMA_NAME: &'static str = "ropeline.CollectorEvent";
    const JSON_SCHEMA: &'static str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ropeline.CollectorEvent","type":"object","required":["stamp_ns","kind","action_id","message"],"properties":{"stamp_ns":{"type":"integer","description":"Log time, ns."},"kind":{"enum":["robot_silent","robot_back","robot_restarted","action_retried","action_dropped","frame_missing"]},"action_id":{"type":["integer","null"],"description":"The action concerned, if any."},"message":{"type":"string"}}}"#;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_messages_round_trip() {
        let req = ActionRequest {
            action_id: 7,
            pick: PixelPoint::new(10.5, 20.25),
            theta_rad: 1.0,
            length_m: 0.05,
            source: Source::Random,
        };
        let json = req.to_json();
        assert_eq!(ActionRequest::from_json(&json).unwrap(), req);
        let text = String::from_utf8(json).unwrap();
        assert!(text.contains("\"source\":\"random\""), "{text}");
        let ev = RobotEvent {
            stamp_ns: 3,
            event: EventKind::ActionFinished { action_id: 7, ok: true },
        };
        assert_eq!(RobotEvent::from_json(&ev.to_json()).unwrap(), ev);
        assert!(
            String::from_utf8(ev.to_json())
                .unwrap()
                .contains("\"kind\":\"action_finished\"")
        );
    }

    #[test]
    fn malformed_json_is_an_error_that_names_the_message() {
        for bad in [
            &b""[..],
            b"{",
            b"null",
            b"{\"action_id\":-1}",
            b"\xff\xfe",
            b"{\"action_id\":1,\"pick\":{\"x\":1,\"y\":2},\"theta_rad\":1,\"length_m\":0.05,\"source\":\"bogus\"}",
        ] {
            let err = ActionRequest::from_json(bad).unwrap_err();
            assert!(err.to_string().contains("ropeline.ActionRequest"), "{err}");
        }
    }

    #[test]
    fn requests_are_validated_against_the_image() {
        let img = ImageSize::new(120, 120);
        let ok = ActionRequest {
            action_id: 1,
            pick: PixelPoint::new(5.0, 5.0),
            theta_rad: 0.5,
            length_m: 0.1,
            source: Source::Demo,
        };
        assert!(ok.validate(img).is_ok());
        let cases = [
            ActionRequest {
                pick: PixelPoint::new(120.0, 5.0),
                ..ok.clone()
            },
            ActionRequest {
                pick: PixelPoint::new(f64::NAN, 5.0),
                ..ok.clone()
            },
            ActionRequest {
                length_m: 0.2,
                ..ok.clone()
            },
            ActionRequest {
                length_m: 0.005,
                ..ok.clone()
            },
            ActionRequest {
                theta_rad: 7.0,
                ..ok.clone()
            },
            ActionRequest {
                theta_rad: -0.1,
                ..ok.clone()
            },
        ];
        for c in cases {
            let err = c.validate(img).unwrap_err();
            assert!(
                matches!(err, BusCodecError::InvalidAction { action_id: 1, .. }),
                "{err}"
            );
        }
    }

    #[test]
    fn json_schemas_are_valid_json() {
        for s in [
            ActionRequest::JSON_SCHEMA,
            ActionResult::JSON_SCHEMA,
            ResetRequest::JSON_SCHEMA,
            ResetResult::JSON_SCHEMA,
            CaptureResult::JSON_SCHEMA,
            RobotState::JSON_SCHEMA,
            RobotEvent::JSON_SCHEMA,
            BusError::JSON_SCHEMA,
            RobotInfo::JSON_SCHEMA,
            ActionProposal::JSON_SCHEMA,
            CollectorEvent::JSON_SCHEMA,
        ] {
            serde_json::from_str::<serde_json::Value>(s).unwrap();
        }
    }

    #[test]
    fn reset_requests_carry_an_optional_rope_state() {
        // An ordinary reset reads and writes exactly as before the field existed.
        let plain = ResetRequest::from_json(br#"{"reset_id":3,"reason":"every_n_actions"}"#).unwrap();
        assert_eq!(plain.rope_state, None);
        assert_eq!(
            String::from_utf8(plain.to_json()).unwrap(),
            r#"{"reset_id":3,"reason":"every_n_actions"}"#
        );
        let state = serde_json::json!({"segments": [{"x": 0.1, "y": 0.2, "z": 0.0065}], "radius_m": 0.0065});
        let to_state = ResetRequest {
            reset_id: 4,
            reason: "demonstration_start".into(),
            rope_state: Some(state.clone()),
        };
        let back = ResetRequest::from_json(&to_state.to_json()).unwrap();
        assert_eq!(back, to_state);
        assert_eq!(back.rope_state, Some(state));
        assert!(ResetRequest::from_json(br#"{"reset_id":1,"reason":"x","rope":1}"#).is_err());
    }

    #[test]
    fn action_results_carry_slips_and_old_results_without_the_field_still_decode() {
        // An action result exactly as logs written before `slipped` existed carry it.
        let old = br#"{"action_id":5,"ok":true,"error":null,"grasped":true,"grasped_segment":12,"settled":true,"started_at_ns":1000,"settled_at_ns":31000,"frame_before":7,"frame_after":9,"physics_steps":170}"#;
        let decoded = ActionResult::from_json(old).unwrap();
        assert!(!decoded.slipped);
        assert_eq!(
            (decoded.action_id, decoded.grasped_segment, decoded.frame_after),
            (5, Some(12), 9)
        );

        let slipped = ActionResult {
            slipped: true,
            ..decoded
        };
        let json = String::from_utf8(slipped.to_json()).unwrap();
        assert!(json.contains("\"slipped\":true"), "{json}");
        assert_eq!(ActionResult::from_json(json.as_bytes()).unwrap(), slipped);

        let schema: serde_json::Value = serde_json::from_str(ActionResult::JSON_SCHEMA).unwrap();
        assert_eq!(schema["properties"]["slipped"]["type"], "boolean");
        let required = schema["required"].as_array().unwrap();
        assert!(
            !required.iter().any(|r| r == "slipped"),
            "old logs lack it: {required:?}"
        );
        assert!(required.iter().any(|r| r == "physics_steps"));
    }
}
