//! The camera link: frames/s and MB/s of 240×240 RGB frames (ROS 2 Image in CDR) from one Zenoh
//! session to another over loopback TCP, with `CongestionControl::Block`, beside a plain TCP
//! loopback socket moving the same bytes in the same run.
//!
//! `cargo bench -p ropeline-robot --bench link` (`FRAMES=` sets the frame count); figures go to
//! `bench/results/link.json`.

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::time::{Duration, Instant};

use ropeline_benchkit::Results;
use ropeline_schemas::ImageSize;
use ropeline_schemas::bus::{CameraImage, FrameHeader};
use ropeline_schemas::link::zenoh_config_json5;
use serde_json::json;
use zenoh::Wait;
use zenoh::qos::CongestionControl;

fn frame() -> Vec<u8> {
    let size = ImageSize::new(240, 240);
    let rgb: Vec<u8> = (0..size.pixel_count() as usize * 3)
        .map(|i| (i * 31 % 251) as u8)
        .collect();
    CameraImage::rgb(0, size, rgb).to_cdr()
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn zenoh_link(payload: &[u8], frames: usize) -> Duration {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let open = |listen: &[String], connect: &[String]| {
        zenoh::open(zenoh::Config::from_json5(&zenoh_config_json5(listen, connect)).unwrap())
            .wait()
            .unwrap()
    };
    let publisher_session = open(std::slice::from_ref(&endpoint), &[]);
    let subscriber_session = open(&[], &[endpoint]);
    let (tx, rx) = std::sync::mpsc::sync_channel::<usize>(1024);
    let _sub = subscriber_session
        .declare_subscriber("bench/camera/rgb")
        .callback(move |s| {
            let _ = tx.send(s.payload().len());
        })
        .wait()
        .unwrap();
    let publisher = publisher_session
        .declare_publisher("bench/camera/rgb")
        .congestion_control(CongestionControl::Block)
        .wait()
        .unwrap();
    // Wait until the subscription is known to the publisher.
    while publisher
        .matching_status()
        .wait()
        .map(|m| !m.matching())
        .unwrap_or(true)
    {
        std::thread::sleep(Duration::from_millis(10));
    }
    let started = Instant::now();
    let sender = std::thread::scope(|scope| {
        let h = scope.spawn(|| {
            for i in 0..frames {
                let header = FrameHeader {
                    frame_id: i as u64,
                    stamp_ns: i as i64,
                }
                .encode()
                .to_vec();
                publisher.put(payload.to_vec()).attachment(header).wait().unwrap();
            }
        });
        let mut received = 0;
        while received < frames {
            let n = rx
                .recv_timeout(Duration::from_secs(30))
                .expect("zenoh frame lost or link stalled");
            assert_eq!(n, payload.len());
            received += 1;
        }
        h.join().unwrap();
        started.elapsed()
    });
    drop(publisher);
    subscriber_session.close().wait().unwrap();
    publisher_session.close().wait().unwrap();
    sender
}

fn tcp_link(payload: &[u8], frames: usize) -> Duration {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    let len = payload.len();
    let receiver = std::thread::spawn(move || {
        let (mut s, _) = listener.accept().unwrap();
        let mut buf = vec![0u8; len];
        for _ in 0..frames {
            let mut n = [0u8; 4];
            s.read_exact(&mut n).unwrap();
            assert_eq!(u32::from_le_bytes(n) as usize, len);
            s.read_exact(&mut buf).unwrap();
        }
    });
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_nodelay(true).unwrap();
    let started = Instant::now();
    for _ in 0..frames {
        // Copy like the Zenoh side does, so both move owned buffers.
        let owned = payload.to_vec();
        s.write_all(&(owned.len() as u32).to_le_bytes()).unwrap();
        s.write_all(&owned).unwrap();
    }
    receiver.join().unwrap();
    started.elapsed()
}

fn report(name: &str, bytes: usize, frames: usize, d: Duration) -> f64 {
    let fps = frames as f64 / d.as_secs_f64();
    let mbs = fps * bytes as f64 / 1e6;
    println!(
        "{name:<22} {fps:>9.0} frames/s {mbs:>9.1} MB/s  ({frames} frames in {:.3} s)",
        d.as_secs_f64()
    );
    fps
}

fn main() {
    ropeline_benchkit::allocate_like_the_binary();
    let frames: usize = std::env::var("FRAMES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3000);
    let payload = frame();
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    println!(
        "camera link: 240x240 rgb8 CDR frames of {} B, loopback, {cores} cores",
        payload.len()
    );
    // Warm both paths once.
    zenoh_link(&payload, 50);
    tcp_link(&payload, 50);
    let z = report("zenoh (Block)", payload.len(), frames, zenoh_link(&payload, frames));
    let t = report("plain TCP socket", payload.len(), frames, tcp_link(&payload, frames));
    println!("zenoh / plain TCP      {:.2}x", z / t);
    let mut results = Results::new("link");
    results
        .setting("frame_bytes", json!(payload.len()))
        .setting("frames", json!(frames));
    results.row(json!({
        "zenoh_frames_per_s": z,
        "zenoh_mb_s": z * payload.len() as f64 / 1e6,
        "tcp_frames_per_s": t,
        "tcp_mb_s": t * payload.len() as f64 / 1e6,
        "ratio": z / t,
    }));
    results.write();
}
