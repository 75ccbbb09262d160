"""The Python side of tests/ros2_rosbags.rs: a rosbag2 bag folder written by the `rosbags` package
(its rosbag2 Writer with the MCAP storage plugin and its ROS 2 Jazzy type store), not by
ropeline's own writer, so that ingest is checked against an independent rosbag2 implementation.

It records what a RealSense on a rope robot gives `ros2 bag record -s mcap`: a 30 Hz colour
`sensor_msgs/msg/Image` (rgb8), the aligned `16UC1` depth and `sensor_msgs/msg/CameraInfo`, all
stamped in `header.stamp` with a little jitter and logged when they reach the recorder (a few
milliseconds later, in arrival order), a red rope on a green table that moves with every
pick-and-place, the actions as JSON in `std_msgs/msg/String` (start, done, one reset between two
episodes), and a `/rosout` topic nothing maps. Then it writes, as JSON, what a correct ingest
takes from it, computed here from the stamps it wrote: for every action its pick and place, its
source, its episode, and the stamp and the SHA-256 of the rgb8 pixels and of the 16UC1 depth of
the last colour frame stamped before it started and of the first stamped `settle_s` or more after
it was done; plus the calibration and the camera intrinsics.

With `--message-compression` each message is zstd-compressed by itself, as `ros2 bag record
--compression-mode message` does, which ingest refuses by name.

Usage: write_bag.py BAG_FOLDER EXPECTED_JSON [--seed N] [--actions N] [--zstd | --message-compression]
"""

import argparse
import hashlib
import json
import sys

import numpy as np
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

WIDTH, HEIGHT = 128, 96
FPS = 30
# The table the image spans, metres: the calibration is top-down, centred on the table frame.
TABLE_WIDTH_M = 0.5
ACTION_S, SETTLE_S, IDLE_S = 1.0, 0.5, 0.4
# 2025-12-25 10:00:00 UTC.
T0_NS = 1_766_656_800_000_000_000

COLOUR_TOPIC = "/camera/color/image_raw"
DEPTH_TOPIC = "/camera/aligned_depth_to_color/image_raw"
INFO_TOPIC = "/camera/color/camera_info"
ACTION_TOPIC = "/rope/action"
ROSOUT_TOPIC = "/rosout"

ROPE = np.array([200, 25, 25], dtype=np.int16)
TABLE = np.array([40, 140, 40], dtype=np.int16)


def sensor_qos():
    """The QoS realsense2_camera offers its image topics (reliable, volatile, keep last 1)."""
    forever = QosTime(sec=9223372036, nsec=854775807)
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=1,
        reliability=QosReliability.RELIABLE,
        durability=QosDurability.VOLATILE,
        deadline=forever,
        lifespan=forever,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=forever,
        avoid_ros_namespace_conventions=False,
    )


def render(rng, rope_y):
    """A green table with a 3-pixel red rope across the middle half of row `rope_y`, and sensor
    noise, so no two frames have the same pixels."""
    img = np.empty((HEIGHT, WIDTH, 3), dtype=np.int16)
    img[:, :] = TABLE
    img[rope_y - 1 : rope_y + 2, WIDTH // 4 : 3 * WIDTH // 4] = ROPE
    img += rng.integers(-6, 7, size=img.shape, dtype=np.int16)
    return np.clip(img, 0, 255).astype(np.uint8)


def depth_mm(rng, rope_y):
    """Millimetres from the camera: a table a metre away, the rope a centimetre above it, and a few
    pixels with no return (0), as a RealSense gives at edges."""
    d = np.full((HEIGHT, WIDTH), 1000, dtype=np.uint16)
    d[rope_y - 1 : rope_y + 2, WIDTH // 4 : 3 * WIDTH // 4] = 990
    d += rng.integers(0, 3, size=d.shape, dtype=np.uint16)
    holes = rng.integers(0, WIDTH * HEIGHT, size=12)
    d.reshape(-1)[holes] = 0
    return d


def sha256(a):
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("bag")
    p.add_argument("expected")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--actions", type=int, default=8)
    p.add_argument("--zstd", action="store_true", help="zstd chunks, as rosbag2_storage_mcap's zstd_fast and zstd_small presets write (its default is uncompressed)")
    p.add_argument("--message-compression", action="store_true", help="each message zstd-compressed by itself")
    args = p.parse_args()
    rng = np.random.default_rng(args.seed)
    ts = get_typestore(Stores.ROS2_JAZZY)
    Image = ts.types["sensor_msgs/msg/Image"]
    CameraInfo = ts.types["sensor_msgs/msg/CameraInfo"]
    RegionOfInterest = ts.types["sensor_msgs/msg/RegionOfInterest"]
    String = ts.types["std_msgs/msg/String"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    Log = ts.types["rcl_interfaces/msg/Log"]

    def header(stamp_ns, frame_id="camera_color_optical_frame"):
        return Header(stamp=Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9), frame_id=frame_id)

    period = 10**9 // FPS
    # Where the rope lies before each action (and after the last), 10 to 16 pixels apart.
    ys = [HEIGHT // 2]
    for k in range(args.actions):
        y, d = ys[-1], int(rng.integers(10, 17))
        down = y + d + 6 < HEIGHT and (k % 2 == 0 or y - d < 6)
        ys.append(y + d if down else y - d)
    starts = []
    t = T0_NS + 4 * period + period // 3
    for _ in range(args.actions):
        starts.append(t)
        t += int((ACTION_S + SETTLE_S + IDLE_S) * 1e9) + int(rng.integers(0, period))
    dones = [s + int(ACTION_S * 1e9) + int(rng.integers(-5, 5)) * 1_000_000 for s in starts]
    end = dones[-1] + int((SETTLE_S + 0.4) * 1e9)
    reset_before = args.actions // 2

    def rope_at(stamp):
        y = ys[0]
        for k, (s, d) in enumerate(zip(starts, dones)):
            if stamp < s:
                break
            if stamp < d:
                y = (ys[k] + ys[k + 1]) // 2
            elif stamp < d + int(SETTLE_S * 1e9):
                y = ys[k + 1] + 1
            else:
                y = ys[k + 1]
        return y

    # Colour frames stamped at 30 Hz with up to ±0.3 ms of jitter, as a RealSense's are.
    stamps = []
    s = T0_NS
    while s < end:
        stamps.append(s + int(rng.integers(-300_000, 300_001)))
        s += period

    scale = WIDTH / TABLE_WIDTH_M
    table_to_image = [[scale, 0.0, WIDTH / 2], [0.0, -scale, HEIGHT / 2], [0.0, 0.0, 1.0]]
    fx = WIDTH * 0.96
    k_matrix = [fx, 0.0, WIDTH / 2, 0.0, fx, HEIGHT / 2, 0.0, 0.0, 1.0]
    p_matrix = [fx, 0.0, WIDTH / 2, 0.0, 0.0, fx, HEIGHT / 2, 0.0, 0.0, 0.0, 1.0, 0.0]
    distortion = [0.01, -0.02, 0.0, 0.0, 0.0]

    pending = []  # (receive ns, order, topic, cdr)
    frames = []  # (stamp, rgb sha, depth sha)
    for i, stamp in enumerate(stamps):
        y = rope_at(stamp)
        rgb = render(rng, y)
        depth = depth_mm(rng, y)
        frames.append((stamp, sha256(rgb), sha256(depth.astype("<u2"))))
        receive = stamp + int(rng.integers(6_000_000, 15_000_000))
        img = Image(
            header=header(stamp),
            height=HEIGHT,
            width=WIDTH,
            encoding="rgb8",
            is_bigendian=0,
            step=WIDTH * 3,
            data=rgb.reshape(-1),
        )
        pending.append((receive, 0, COLOUR_TOPIC, ts.serialize_cdr(img, Image.__msgtype__)))
        dimg = Image(
            header=header(stamp),
            height=HEIGHT,
            width=WIDTH,
            encoding="16UC1",
            is_bigendian=0,
            step=WIDTH * 2,
            data=depth.astype("<u2").view(np.uint8).reshape(-1),
        )
        pending.append((receive + 1_200_000, 1, DEPTH_TOPIC, ts.serialize_cdr(dimg, Image.__msgtype__)))
        info = CameraInfo(
            header=header(stamp),
            height=HEIGHT,
            width=WIDTH,
            distortion_model="plumb_bob",
            d=np.array(distortion, dtype=np.float64),
            k=np.array(k_matrix, dtype=np.float64),
            r=np.array([1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], dtype=np.float64),
            p=np.array(p_matrix, dtype=np.float64),
            binning_x=0,
            binning_y=0,
            roi=RegionOfInterest(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
        )
        pending.append((receive + 400_000, 2, INFO_TOPIC, ts.serialize_cdr(info, CameraInfo.__msgtype__)))
        if i % FPS == 0:
            log = Log(
                stamp=Time(sec=receive // 10**9, nanosec=receive % 10**9),
                level=20,
                name="camera.camera",
                msg=f"frame {i}",
                file="rs_node.cpp",
                function="publishFrame",
                line=100,
            )
            pending.append((receive + 50_000, 3, ROSOUT_TOPIC, ts.serialize_cdr(log, Log.__msgtype__)))

    def publish(stamp, obj):
        text = json.dumps(obj)
        cdr = ts.serialize_cdr(String(data=text), String.__msgtype__)
        pending.append((stamp + 1_000_000, 4, ACTION_TOPIC, cdr))

    expected_actions = []
    episode = 0
    for k in range(args.actions):
        if k == reset_before and k > 0:
            # Halfway through the rest before the action: the frames after it are the next episode's.
            t = starts[k] - int(IDLE_S * 0.5e9)
            publish(t, {"phase": "reset", "stamp_ns": t})
            episode += 1
        pick = [WIDTH / 2 + 0.5, ys[k] + 0.5]
        place = [WIDTH / 2 + 0.5 + float(rng.integers(-4, 5)), ys[k + 1] + 0.5]
        source = "demo" if k == 1 else "random"
        start = {"id": 100 + k, "phase": "start", "stamp_ns": starts[k]}
        done = {"id": 100 + k, "phase": "done", "stamp_ns": dones[k]}
        # Both forms of a pixel the mapping takes, and the pick and place with either phase.
        place_json = {"x": place[0], "y": place[1]} if k % 3 == 2 else place
        (done if k % 4 == 3 else start).update({"pick": pick, "place": place_json})
        if source != "random":
            start["source"] = source
        publish(starts[k], start)
        publish(dones[k], done)
        before = max(i for i, f in enumerate(frames) if f[0] < starts[k])
        target = dones[k] + int(SETTLE_S * 1e9)
        after = min(i for i, f in enumerate(frames) if f[0] >= target)
        expected_actions.append(
            {
                "id": 100 + k,
                "episode": episode,
                "source": source,
                "pick": pick,
                "place": place,
                "start_ns": starts[k],
                "done_ns": dones[k],
                "before": {"stamp_ns": frames[before][0], "rgb_sha256": frames[before][1], "depth_sha256": frames[before][2]},
                "after": {"stamp_ns": frames[after][0], "rgb_sha256": frames[after][1], "depth_sha256": frames[after][2]},
            }
        )

    writer = Writer(args.bag, version=9, storage_plugin=StoragePlugin.MCAP)
    if args.zstd:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    elif args.message_compression:
        writer.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)
    counts = {}
    with writer:
        types = {
            COLOUR_TOPIC: Image,
            DEPTH_TOPIC: Image,
            INFO_TOPIC: CameraInfo,
            ROSOUT_TOPIC: Log,
            ACTION_TOPIC: String,
        }
        conns = {
            topic: writer.add_connection(topic, t.__msgtype__, typestore=ts, offered_qos_profiles=[sensor_qos()])
            for topic, t in types.items()
        }
        pending.sort(key=lambda m: (m[0], m[1]))
        for receive, _, topic, cdr in pending:
            writer.write(conns[topic], receive, cdr)
            counts[topic] = counts.get(topic, 0) + 1

    out = {
        "width": WIDTH,
        "height": HEIGHT,
        "table_to_image": table_to_image,
        "settle_s": SETTLE_S,
        "topics": {"rgb": COLOUR_TOPIC, "depth": DEPTH_TOPIC, "camera_info": INFO_TOPIC, "action": ACTION_TOPIC},
        "foreign_topics": {ROSOUT_TOPIC: counts[ROSOUT_TOPIC]},
        "messages": len(pending),
        "frames": len(frames),
        "episodes": episode + 1,
        "camera_info": {"k": k_matrix, "p": p_matrix, "d": distortion, "distortion_model": "plumb_bob"},
        "actions": expected_actions,
    }
    with open(args.expected, "w") as f:
        json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
