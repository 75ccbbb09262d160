//! What a message looks like on the wire in each key space. ropeline's own carries JSON as it is,
//! error replies as Zenoh error replies, and a [`FrameHeader`] as every camera sample's
//! attachment. A ROS 2 key space carries the same JSON inside ROS 2 CDR (requests and replies as
//! `ropeline_interfaces/srv/JsonCall`, state, events and proposals as `std_msgs/msg/String`),
//! answers every query with an ordinary reply (a ROS 2 client reads no Zenoh error), and gives
//! every sample rmw_zenoh's [`Ros2Attachment`]: a camera frame's id is its sequence number, its
//! time the image's `header.stamp`.

use super::cdr::{FrameHeader, header_stamp_ns};
use super::error::BusCodecError;
use super::keys::KeySpace;
use super::ros2keys::Ros2KeySpace;
use super::ros2msg::{
    GID_LEN, Ros2Attachment, json_call_request_from_cdr, json_call_request_to_cdr, json_call_response_from_cdr,
    json_call_response_to_cdr, string_from_cdr, string_to_cdr,
};

/// A reply as it goes on the wire.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WireReply {
    pub payload: Vec<u8>,
    /// Send as a Zenoh error reply (ropeline's key space only).
    pub is_error: bool,
}

impl KeySpace {
    /// Whether this is a ROS 2 key space.
    pub fn is_ros2(&self) -> bool {
        matches!(self, KeySpace::Ros2(_))
    }

    /// A request's payload, from its JSON.
    pub fn request_payload(&self, json: &[u8]) -> Result<Vec<u8>, BusCodecError> {
        match self {
            KeySpace::Ropeline => Ok(json.to_vec()),
            KeySpace::Ros2(_) => json_call_request_to_cdr(json),
        }
    }

    /// A request's JSON, from its payload.
    pub fn request_json(&self, payload: &[u8]) -> Result<Vec<u8>, BusCodecError> {
        match self {
            KeySpace::Ropeline => Ok(payload.to_vec()),
            KeySpace::Ros2(_) => json_call_request_from_cdr(payload).map(String::into_bytes),
        }
    }

    /// A reply (`Ok` a result's JSON, `Err` a `ropeline.BusError`'s) as it goes on the wire.
    pub fn reply_payload(&self, reply: Result<&[u8], &[u8]>) -> Result<WireReply, BusCodecError> {
        match self {
            KeySpace::Ropeline => Ok(match reply {
                Ok(json) => WireReply {
                    payload: json.to_vec(),
                    is_error: false,
                },
                Err(json) => WireReply {
                    payload: json.to_vec(),
                    is_error: true,
                },
            }),
            KeySpace::Ros2(_) => Ok(WireReply {
                payload: json_call_response_to_cdr(reply)?,
                is_error: false,
            }),
        }
    }

    /// A reply's JSON, from what arrived (`Err`: a Zenoh error reply).
    pub fn reply_json(&self, reply: Result<Vec<u8>, Vec<u8>>) -> Result<Result<Vec<u8>, Vec<u8>>, BusCodecError> {
        match (self, reply) {
            (KeySpace::Ropeline, reply) => Ok(reply),
            (KeySpace::Ros2(_), Ok(payload)) => Ok(json_call_response_from_cdr(&payload)?
                .map(String::into_bytes)
                .map_err(String::into_bytes)),
            // A ROS 2 server does not send error replies, but a Zenoh router may.
            (KeySpace::Ros2(_), Err(payload)) => Ok(Err(payload)),
        }
    }

    /// A JSON message published on a topic (state, events, proposals).
    pub fn json_topic_payload(&self, json: &[u8]) -> Result<Vec<u8>, BusCodecError> {
        match self {
            KeySpace::Ropeline => Ok(json.to_vec()),
            KeySpace::Ros2(_) => {
                let text = std::str::from_utf8(json).map_err(|_| BusCodecError::BadString(0))?;
                Ok(string_to_cdr(text))
            }
        }
    }

    /// The JSON of a message published on a topic.
    pub fn json_topic_json(&self, payload: &[u8]) -> Result<Vec<u8>, BusCodecError> {
        match self {
            KeySpace::Ropeline => Ok(payload.to_vec()),
            KeySpace::Ros2(_) => string_from_cdr(payload).map(String::into_bytes),
        }
    }

    /// The attachment of a camera sample of frame `header`, from the publisher `gid`.
    pub fn frame_attachment(&self, header: FrameHeader, gid: [u8; GID_LEN]) -> Vec<u8> {
        match self {
            KeySpace::Ropeline => header.encode().to_vec(),
            KeySpace::Ros2(_) => Ros2Attachment {
                sequence_number: i64::try_from(header.frame_id).unwrap_or(i64::MAX),
                source_timestamp_ns: header.stamp_ns,
                gid,
            }
            .encode()
            .to_vec(),
        }
    }

    /// The frame a camera sample shows, from its attachment and its image. A sample that came
    /// through zenoh-bridge-ros2dds carries no attachment; its frame id is then its stamp in ns.
    pub fn frame_header(&self, attachment: Option<&[u8]>, image_cdr: &[u8]) -> Result<FrameHeader, BusCodecError> {
        match (self, attachment) {
            (KeySpace::Ropeline, Some(a)) => FrameHeader::decode(a),
            (KeySpace::Ropeline, None) => Err(BusCodecError::BadFrameHeader(0)),
            (KeySpace::Ros2(_), Some(a)) => {
                let a = Ros2Attachment::decode(a)?;
                let stamp_ns = header_stamp_ns(image_cdr)?;
                let frame_id =
                    u64::try_from(a.sequence_number).map_err(|_| BusCodecError::BadRos2Attachment(a.encode().len()))?;
                Ok(FrameHeader { frame_id, stamp_ns })
            }
            (KeySpace::Ros2(Ros2KeySpace::Ros2Dds), None) => {
                let stamp_ns = header_stamp_ns(image_cdr)?;
                Ok(FrameHeader {
                    frame_id: stamp_ns as u64,
                    stamp_ns,
                })
            }
            (KeySpace::Ros2(Ros2KeySpace::RmwZenoh { .. }), None) => Err(BusCodecError::BadRos2Attachment(0)),
        }
    }

    /// The attachment of a query or reply in a ROS 2 key space (rmw_zenoh's servers refuse a
    /// query without one); none in ropeline's.
    pub fn call_attachment(&self, sequence_number: i64, timestamp_ns: i64, gid: [u8; GID_LEN]) -> Option<Vec<u8>> {
        self.is_ros2().then(|| {
            Ros2Attachment {
                sequence_number,
                source_timestamp_ns: timestamp_ns,
                gid,
            }
            .encode()
            .to_vec()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::CameraImage;
    use crate::geometry::ImageSize;

    fn spaces() -> [KeySpace; 3] {
        [
            KeySpace::Ropeline,
            KeySpace::Ros2(Ros2KeySpace::RmwZenoh { domain_id: 0 }),
            KeySpace::Ros2(Ros2KeySpace::Ros2Dds),
        ]
    }

    #[test]
    fn requests_replies_and_topics_carry_the_same_json_in_every_space() {
        let json = br#"{"reset_id":1,"reason":"x"}"#;
        for space in spaces() {
            let wire = space.request_payload(json).unwrap();
            assert_eq!(space.request_json(&wire).unwrap(), json, "{space:?}");
            assert_eq!(wire == json, !space.is_ros2(), "{space:?}: ROS 2 wraps the JSON in CDR");
            for reply in [Ok(&json[..]), Err(&b"{\"kind\":\"busy\",\"message\":\"m\"}"[..])] {
                let sent = space.reply_payload(reply).unwrap();
                assert_eq!(sent.is_error, reply.is_err() && !space.is_ros2(), "{space:?}");
                let arrived = if sent.is_error {
                    Err(sent.payload)
                } else {
                    Ok(sent.payload)
                };
                let back = space.reply_json(arrived).unwrap();
                assert_eq!(back, reply.map(<[u8]>::to_vec).map_err(<[u8]>::to_vec), "{space:?}");
            }
            let topic = space.json_topic_payload(json).unwrap();
            assert_eq!(space.json_topic_json(&topic).unwrap(), json);
        }
        let ros = spaces()[1];
        assert!(ros.request_json(b"{\"not\":\"cdr\"}").is_err());
        assert!(ros.reply_json(Ok(vec![0, 1, 0, 0, 1])).is_err());
    }

    #[test]
    fn camera_samples_name_their_frame_in_every_space() {
        let image = CameraImage::rgb(30_000_000_007, ImageSize::new(2, 1), vec![1, 2, 3, 4, 5, 6]).to_cdr();
        let header = FrameHeader {
            frame_id: 41,
            stamp_ns: 30_000_000_007,
        };
        for space in spaces() {
            let attachment = space.frame_attachment(header, [9; GID_LEN]);
            assert_eq!(attachment.len(), if space.is_ros2() { 33 } else { 16 });
            assert_eq!(
                space.frame_header(Some(&attachment), &image).unwrap(),
                header,
                "{space:?}"
            );
        }
        // Through zenoh-bridge-ros2dds a frame has no attachment: its stamp names it.
        let bridged = KeySpace::Ros2(Ros2KeySpace::Ros2Dds)
            .frame_header(None, &image)
            .unwrap();
        assert_eq!(bridged.frame_id, 30_000_000_007);
        assert!(
            spaces()[1].frame_header(None, &image).is_err(),
            "rmw_zenoh always attaches"
        );
        assert!(KeySpace::Ropeline.frame_header(None, &image).is_err());
        assert!(spaces()[1].call_attachment(1, 2, [0; GID_LEN]).is_some());
        assert!(KeySpace::Ropeline.call_attachment(1, 2, [0; GID_LEN]).is_none());
    }
}
