//! The fuzz targets' bodies: each takes arbitrary bytes to one of ropeline's decoders of outside
//! input, exactly as the program calls it, and must return (with an error or not) without
//! panicking or allocating without bound. `fuzz/` runs them under libFuzzer (`make fuzz`);
//! `tests/corpus.rs` replays every input kept under `fuzz/corpus/` in `make test`, so an input
//! that once crashed a decoder stays a test.
//!
//! It decodes nothing itself and judges no result beyond "no panic": the decoders' own tests
//! check what they return.

use std::io::Write;

use ropeline_schemas::ImageSize;
use ropeline_schemas::bus::{
    ActionRequest, ActionResult, CameraImage, CameraInfo, FrameHeader, JsonMessage, KeySpace, ResetRequest, RobotEvent,
    RobotInfo, Ros2Attachment, json_call_request_from_cdr, json_call_response_from_cdr,
};

/// A fuzz target's body.
pub type Target = fn(&[u8]);

/// Every fuzz target, by the name of its corpus folder.
pub const TARGETS: &[(&str, Target)] = &[
    ("mcap_log", mcap_log),
    ("bus_message", bus_message),
    ("store_manifest", store_manifest),
    ("shard_file", shard_file),
    ("image", image),
];

/// The MCAP reader as ingest runs it, on `data` as a log file.
pub fn mcap_log(data: &[u8]) {
    let Ok(mut file) = tempfile::NamedTempFile::new() else {
        return;
    };
    if file.write_all(data).and_then(|()| file.flush()).is_err() {
        return;
    }
    let limits = ropeline_ingest::reader::ReadLimits {
        max_record_bytes: 64 << 20,
    };
    let mut events = 0u64;
    let _ = ropeline_ingest::reader::read_log(file.path(), limits, &mut |_| events += 1);
}

/// Every message decoder of the bus, on `data` as that message.
pub fn bus_message(data: &[u8]) {
    let _ = ActionRequest::from_json(data).map(|r| r.validate(ImageSize::new(240, 240)));
    let _ = ActionResult::from_json(data);
    let _ = ResetRequest::from_json(data);
    let _ = RobotEvent::from_json(data);
    let _ = RobotInfo::from_json(data);
    let _ = CameraImage::from_cdr(data);
    let _ = FrameHeader::decode(data);
    // The ROS 2 key spaces' decoders, as the client and the robot node run them.
    let _ = Ros2Attachment::decode(data);
    let _ = CameraInfo::from_cdr(data);
    let _ = json_call_response_from_cdr(data);
    let _ = json_call_request_from_cdr(data);
    for space in [KeySpace::from_name("rmw_zenoh", 0), KeySpace::from_name("ros2dds", 0)]
        .into_iter()
        .flatten()
    {
        let (attachment, image) = data.split_at(data.len().min(33));
        let _ = space.frame_header(Some(attachment), image);
        let _ = space.frame_header(None, data);
        let _ = space.json_topic_json(data);
    }
}

/// A store manifest.
pub fn store_manifest(data: &[u8]) {
    // Named as snapshot 0, the seeds' id, so inputs get past the name check to the contents.
    let _ = ropeline_store::Manifest::from_json("_snapshots/00000000000000000000.json", data);
}

/// One shard file, at the input sizes the presets use.
pub fn shard_file(data: &[u8]) {
    for input_size in [16, 64] {
        let _ = ropeline_shard::parse_shard_bytes(std::path::Path::new("fuzz.bin"), data, input_size);
    }
}

/// The image decoders, as the store's frames and image folders are read.
pub fn image(data: &[u8]) {
    let _ = ropeline_vision::decode_image(data);
    for encoding in ["png", "rgb8", "jpeg"] {
        let _ = ropeline_vision::decode_frame(encoding, ImageSize::new(48, 40), data);
    }
}
