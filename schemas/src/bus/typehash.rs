//! ROS 2 type descriptions and their RIHS01 type hashes (REP-2011, REP-2016), for the ROS 2 types
//! the bus carries in a ROS 2 key space: `sensor_msgs/msg/Image`, `sensor_msgs/msg/CameraInfo`,
//! `std_msgs/msg/String` and ropeline's own service `ropeline_interfaces/srv/JsonCall`.
//!
//! The hash is rosidl's (`rosidl_generator_type_description.calculate_type_hash`): the SHA-256 of
//! the type's description as Python's `json.dumps(..., separators=(', ', ': '))` writes it — the
//! type's fields, then every type it refers to, sorted by name, default values left out — hex
//! encoded after `RIHS01_`. A service is described by three fields (`request_message`,
//! `response_message`, `event_message`) and refers to its `_Request`, `_Response` and `_Event`
//! messages, the event one made by rosidl around `service_msgs/msg/ServiceEventInfo`.

use std::fmt::Write as _;
use std::sync::OnceLock;

use sha2::{Digest, Sha256};

/// The prefix of a version-1 ROS interface hash.
pub const RIHS01_PREFIX: &str = "RIHS01_";

/// One field of a type description: its name, `FieldType` id (type_description_interfaces'
/// `FieldType.msg`), array or bounded-sequence capacity, and the nested type's name, if any.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Field {
    pub name: &'static str,
    pub type_id: u8,
    pub capacity: u64,
    pub nested: &'static str,
}

/// `FieldType` ids used here.
pub mod field_type {
    pub const NESTED: u8 = 1;
    pub const INT32: u8 = 6;
    pub const UINT32: u8 = 7;
    pub const INT64: u8 = 8;
    pub const UINT8: u8 = 3;
    pub const BOOLEAN: u8 = 15;
    pub const STRING: u8 = 17;
    pub const UINT8_ARRAY: u8 = 51;
    pub const DOUBLE_ARRAY: u8 = 59;
    pub const NESTED_BOUNDED_SEQUENCE: u8 = 97;
    pub const UINT8_SEQUENCE: u8 = 147;
    pub const DOUBLE_SEQUENCE: u8 = 155;
}

use field_type as ft;

/// A field of a basic type.
pub const fn basic(name: &'static str, type_id: u8) -> Field {
    Field {
        name,
        type_id,
        capacity: 0,
        nested: "",
    }
}

/// A fixed-size array (or, with a nested type id, a bounded sequence) of `capacity`.
pub const fn sized(name: &'static str, type_id: u8, capacity: u64, nested: &'static str) -> Field {
    Field {
        name,
        type_id,
        capacity,
        nested,
    }
}

/// A field holding one message of type `nested`.
pub const fn nested(name: &'static str, nested: &'static str) -> Field {
    sized(name, ft::NESTED, 0, nested)
}

/// One type's own fields (its individual description).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TypeDef {
    pub name: &'static str,
    pub fields: &'static [Field],
}

/// The individual descriptions of every type the bus's ROS 2 types refer to, their own included;
/// the message definitions are ROS 2's (common_interfaces, rcl_interfaces' service_msgs).
pub const TYPES: &[TypeDef] = &[
    TypeDef {
        name: "builtin_interfaces/msg/Time",
        fields: &[basic("sec", ft::INT32), basic("nanosec", ft::UINT32)],
    },
    TypeDef {
        name: "std_msgs/msg/Header",
        fields: &[
            nested("stamp", "builtin_interfaces/msg/Time"),
            basic("frame_id", ft::STRING),
        ],
    },
    TypeDef {
        name: "std_msgs/msg/String",
        fields: &[basic("data", ft::STRING)],
    },
    TypeDef {
        name: "sensor_msgs/msg/Image",
        fields: &[
            nested("header", "std_msgs/msg/Header"),
            basic("height", ft::UINT32),
            basic("width", ft::UINT32),
            basic("encoding", ft::STRING),
            basic("is_bigendian", ft::UINT8),
            basic("step", ft::UINT32),
            basic("data", ft::UINT8_SEQUENCE),
        ],
    },
    TypeDef {
        name: "sensor_msgs/msg/RegionOfInterest",
        fields: &[
            basic("x_offset", ft::UINT32),
            basic("y_offset", ft::UINT32),
            basic("height", ft::UINT32),
            basic("width", ft::UINT32),
            basic("do_rectify", ft::BOOLEAN),
        ],
    },
    TypeDef {
        name: "sensor_msgs/msg/CameraInfo",
        fields: &[
            nested("header", "std_msgs/msg/Header"),
            basic("height", ft::UINT32),
            basic("width", ft::UINT32),
            basic("distortion_model", ft::STRING),
            basic("d", ft::DOUBLE_SEQUENCE),
            sized("k", ft::DOUBLE_ARRAY, 9, ""),
            sized("r", ft::DOUBLE_ARRAY, 9, ""),
            sized("p", ft::DOUBLE_ARRAY, 12, ""),
            basic("binning_x", ft::UINT32),
            basic("binning_y", ft::UINT32),
            nested("roi", "sensor_msgs/msg/RegionOfInterest"),
        ],
    },
    TypeDef {
        // `char[16] client_gid` in the .msg: ROS 2 maps `char` to uint8.
        name: "service_msgs/msg/ServiceEventInfo",
        fields: &[
            basic("event_type", ft::UINT8),
            nested("stamp", "builtin_interfaces/msg/Time"),
            sized("client_gid", ft::UINT8_ARRAY, 16, ""),
            basic("sequence_number", ft::INT64),
        ],
    },
    TypeDef {
        name: "ropeline_interfaces/srv/JsonCall_Request",
        fields: &[basic("json", ft::STRING)],
    },
    TypeDef {
        name: "ropeline_interfaces/srv/JsonCall_Response",
        fields: &[basic("ok", ft::BOOLEAN), basic("json", ft::STRING)],
    },
    TypeDef {
        name: "ropeline_interfaces/srv/JsonCall_Event",
        fields: &service_event_fields(
            "ropeline_interfaces/srv/JsonCall_Request",
            "ropeline_interfaces/srv/JsonCall_Response",
        ),
    },
    TypeDef {
        name: "ropeline_interfaces/srv/JsonCall",
        fields: &service_fields(
            "ropeline_interfaces/srv/JsonCall_Request",
            "ropeline_interfaces/srv/JsonCall_Response",
            "ropeline_interfaces/srv/JsonCall_Event",
        ),
    },
];

/// The fields rosidl gives a service's `_Event` message.
pub const fn service_event_fields(request: &'static str, response: &'static str) -> [Field; 3] {
    [
        nested("info", "service_msgs/msg/ServiceEventInfo"),
        sized("request", ft::NESTED_BOUNDED_SEQUENCE, 1, request),
        sized("response", ft::NESTED_BOUNDED_SEQUENCE, 1, response),
    ]
}

/// The fields that describe a service type itself.
pub const fn service_fields(request: &'static str, response: &'static str, event: &'static str) -> [Field; 3] {
    [
        nested("request_message", request),
        nested("response_message", response),
        nested("event_message", event),
    ]
}

/// The RIHS01 hash of `name` described by `registry`, or `None` if it or a type it refers to is
/// missing from the registry.
pub fn type_hash_in(registry: &[TypeDef], name: &str) -> Option<String> {
    let json = description_json(registry, name)?;
    let digest = Sha256::digest(json.as_bytes());
    let mut out = String::with_capacity(RIHS01_PREFIX.len() + 64);
    out.push_str(RIHS01_PREFIX);
    for b in digest {
        let _ = write!(out, "{b:02x}");
    }
    Some(out)
}

/// The hashed form of `name`'s full type description.
fn description_json(registry: &[TypeDef], name: &str) -> Option<String> {
    let find = |n: &str| registry.iter().find(|t| t.name == n);
    let top = find(name)?;
    let mut referenced: Vec<&'static str> = Vec::new();
    let mut queue: Vec<&'static str> = nested_names(top).collect();
    while let Some(n) = queue.pop() {
        if !referenced.contains(&n) {
            referenced.push(n);
            queue.extend(nested_names(find(n)?));
        }
    }
    referenced.sort_unstable();
    let refs: Option<Vec<String>> = referenced.iter().map(|n| find(n).map(individual_json)).collect();
    Some(format!(
        "{{\"type_description\": {}, \"referenced_type_descriptions\": [{}]}}",
        individual_json(top),
        refs?.join(", ")
    ))
}

fn nested_names(t: &TypeDef) -> impl Iterator<Item = &'static str> + '_ {
    t.fields.iter().map(|f| f.nested).filter(|n| !n.is_empty())
}

fn individual_json(t: &TypeDef) -> String {
    let fields: Vec<String> = t
        .fields
        .iter()
        .map(|f| {
            format!(
                "{{\"name\": \"{}\", \"type\": {{\"type_id\": {}, \"capacity\": {}, \"string_capacity\": 0, \"nested_type_name\": \"{}\"}}}}",
                f.name, f.type_id, f.capacity, f.nested
            )
        })
        .collect();
    format!("{{\"type_name\": \"{}\", \"fields\": [{}]}}", t.name, fields.join(", "))
}

/// The ROS 2 types the bus carries in a ROS 2 key space.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RosType {
    /// `sensor_msgs/msg/Image`: the camera's RGB and depth images.
    Image,
    /// `sensor_msgs/msg/CameraInfo`: the camera's intrinsics, with every RGB image.
    CameraInfo,
    /// `std_msgs/msg/String`: robot state, events and action proposals, each holding its JSON.
    String,
    /// `ropeline_interfaces/srv/JsonCall`: every robot service (request JSON in, JSON out).
    JsonCall,
}

impl RosType {
    pub const ALL: [RosType; 4] = [RosType::Image, RosType::CameraInfo, RosType::String, RosType::JsonCall];

    /// The ROS 2 type name, e.g. `sensor_msgs/msg/Image`.
    pub fn name(self) -> &'static str {
        match self {
            RosType::Image => "sensor_msgs/msg/Image",
            RosType::CameraInfo => "sensor_msgs/msg/CameraInfo",
            RosType::String => "std_msgs/msg/String",
            RosType::JsonCall => "ropeline_interfaces/srv/JsonCall",
        }
    }

    /// The type as DDS names it and rmw_zenoh writes it into keys, e.g.
    /// `sensor_msgs::msg::dds_::Image_`.
    pub fn dds_name(self) -> String {
        let mut parts = self.name().splitn(3, '/');
        let (pkg, kind, ty) = (
            parts.next().unwrap_or_default(),
            parts.next().unwrap_or_default(),
            parts.next().unwrap_or_default(),
        );
        format!("{pkg}::{kind}::dds_::{ty}_")
    }

    /// The RIHS01 type hash, computed once.
    pub fn hash(self) -> &'static str {
        static HASHES: [OnceLock<String>; 4] = [const { OnceLock::new() }; 4];
        let slot = &HASHES[self as usize];
        // Every type and its references are in TYPES (a test checks), so the hash always exists.
        slot.get_or_init(|| type_hash_in(TYPES, self.name()).unwrap_or_default())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `example_interfaces/srv/AddTwoInts` (`int64 a`, `int64 b` → `int64 sum`), the service of
    /// rmw_zenoh's key-expression example.
    const ADD_TWO_INTS: &[TypeDef] = &[
        TypeDef {
            name: "example_interfaces/srv/AddTwoInts_Request",
            fields: &[basic("a", ft::INT64), basic("b", ft::INT64)],
        },
        TypeDef {
            name: "example_interfaces/srv/AddTwoInts_Response",
            fields: &[basic("sum", ft::INT64)],
        },
        TypeDef {
            name: "example_interfaces/srv/AddTwoInts_Event",
            fields: &service_event_fields(
                "example_interfaces/srv/AddTwoInts_Request",
                "example_interfaces/srv/AddTwoInts_Response",
            ),
        },
        TypeDef {
            name: "example_interfaces/srv/AddTwoInts",
            fields: &service_fields(
                "example_interfaces/srv/AddTwoInts_Request",
                "example_interfaces/srv/AddTwoInts_Response",
                "example_interfaces/srv/AddTwoInts_Event",
            ),
        },
    ];

    #[test]
    fn hashes_match_the_values_ros_2_publishes() {
        // ros2/rmw_zenoh docs/design.md, "Topic and Service name mapping to Zenoh key expressions":
        // the `chatter` topic's key and the `add_two_ints` service's key.
        assert_eq!(
            RosType::String.hash(),
            "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
        let registry: Vec<TypeDef> = TYPES.iter().chain(ADD_TWO_INTS).copied().collect();
        assert_eq!(
            type_hash_in(&registry, "example_interfaces/srv/AddTwoInts").unwrap(),
            "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a"
        );
        // ROS 2 Jazzy's generated share/sensor_msgs/msg/Image.json and CameraInfo.json
        // (rosidl_generator_type_description), as `ros2 topic info -v` prints them.
        assert_eq!(
            RosType::Image.hash(),
            "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47"
        );
        assert_eq!(
            RosType::CameraInfo.hash(),
            "RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275"
        );
        // ROS 2 Jazzy's share/builtin_interfaces/msg/Time.json.
        assert_eq!(
            type_hash_in(TYPES, "builtin_interfaces/msg/Time").unwrap(),
            "RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197"
        );
    }

    #[test]
    fn ropelines_service_type_has_a_pinned_hash() {
        // rosidl's calculate_type_hash (rosidl_generator_type_description/__init__.py), run in
        // Python over the description rosidl gives `string json` / `bool ok`, `string json`: the
        // services' keys depend on it, so a change to the type must be a deliberate one.
        assert_eq!(
            RosType::JsonCall.hash(),
            "RIHS01_2ab0d06711cdbc461b4de00fc1af48cff6579bae26166a5b80908a3a25cee9ba"
        );
    }

    #[test]
    fn every_bus_type_is_described_whole_and_hashes_differ() {
        let hashes: Vec<&str> = RosType::ALL.iter().map(|t| t.hash()).collect();
        for (t, h) in RosType::ALL.iter().zip(&hashes) {
            assert!(
                type_hash_in(TYPES, t.name()).is_some(),
                "{t:?} or a reference is missing"
            );
            assert_eq!(h.len(), RIHS01_PREFIX.len() + 64, "{t:?}: {h}");
        }
        let mut unique = hashes.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), hashes.len());
        assert_eq!(type_hash_in(TYPES, "nope/msg/Missing"), None);
    }

    #[test]
    fn dds_names_follow_rmw_zenoh() {
        assert_eq!(RosType::Image.dds_name(), "sensor_msgs::msg::dds_::Image_");
        assert_eq!(RosType::String.dds_name(), "std_msgs::msg::dds_::String_");
        assert_eq!(
            RosType::JsonCall.dds_name(),
            "ropeline_interfaces::srv::dds_::JsonCall_"
        );
    }

    #[test]
    fn a_changed_field_changes_the_hash() {
        let changed: Vec<TypeDef> = TYPES
            .iter()
            .map(|t| match t.name {
                "std_msgs/msg/String" => TypeDef {
                    name: t.name,
                    fields: &[Field {
                        name: "text",
                        type_id: ft::STRING,
                        capacity: 0,
                        nested: "",
                    }],
                },
                _ => *t,
            })
            .collect();
        assert_ne!(
            type_hash_in(&changed, "std_msgs/msg/String").unwrap(),
            RosType::String.hash()
        );
    }
}
