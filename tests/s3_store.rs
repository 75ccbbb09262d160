//! The store on S3, against a real S3 server on 127.0.0.1 (moto's standalone server, from a Python
//! environment the test sets up itself, `tests/s3/setup.sh`): init, ingest of a log read from the
//! bucket, `store check` and `store files`, training from the store, two writers committing at
//! once, and servers lacking the conditional writes commits need (a proxy in front of moto that
//! takes them away, `tests/s3/proxy.rs`). Credentials and the endpoint come from the usual `AWS_*` environment variables, as a
//! user gives them; nothing leaves loopback.
//!
//! Set `SKIP_PYTHON_TESTS=1` (not a `ROPELINE_` name: the binary would read that as a
//! configuration key) to skip it on a machine with no package index.

mod common;
#[path = "s3/proxy.rs"]
mod proxy;

use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{BIN, ok};
use proxy::{Lack, Proxy};

const BUCKET: &str = "ropeline-test";

/// Whether the server checks credentials (moto accepts any by default).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Auth {
    Open,
    Checked,
}

/// moto's server on a free loopback port, stopped on drop.
struct S3Server {
    child: Child,
    port: u16,
    bin: PathBuf,
}

impl Drop for S3Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl S3Server {
    /// `None` when the Python part is skipped.
    fn start() -> Option<Self> {
        Self::start_with(Auth::Open)
    }

    fn start_with(auth: Auth) -> Option<Self> {
        let bin = common::python_env("s3", "the S3 tests are")?;
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let mut server = Command::new(bin.join("moto_server"));
        if auth == Auth::Checked {
            // moto checks signatures after this many requests: the bucket is made unsigned, then
            // only keys moto's IAM knows are served.
            server.env("INITIAL_NO_AUTH_ACTION_COUNT", "1");
        }
        let child = server
            .args(["-H", "127.0.0.1", "-p", &port.to_string()])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start moto_server");
        let server = Self { child, port, bin };
        let started = Instant::now();
        while TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(
                started.elapsed() < Duration::from_secs(60),
                "moto_server did not listen on {port}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        server.python(&format!("s3.create_bucket(Bucket='{BUCKET}')"));
        Some(server)
    }

    fn endpoint(&self) -> String {
        format!("http://127.0.0.1:{}", self.port)
    }

    /// Runs `statement` with `s3`, a boto3 client of this server.
    fn python(&self, statement: &str) -> String {
        let program = format!(
            "import boto3\ns3 = boto3.client('s3', endpoint_url='{}', aws_access_key_id='testing', \
             aws_secret_access_key='testing', region_name='us-east-1')\n{statement}\n",
            self.endpoint()
        );
        let o = Command::new(self.bin.join("python"))
            .args(["-c", &program])
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "{statement}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        String::from_utf8_lossy(&o.stdout).into_owned()
    }

    /// `ropeline <args>` with this server's endpoint and credentials in the environment.
    fn ropeline(&self, args: &[&str]) -> Command {
        let mut c = common::ropeline(args);
        for (key, _) in std::env::vars_os() {
            if key.to_str().is_some_and(|k| k.starts_with("AWS_")) {
                c.env_remove(key);
            }
        }
        c.env("AWS_ENDPOINT", self.endpoint())
            .env("AWS_ALLOW_HTTP", "true")
            .env("AWS_ACCESS_KEY_ID", "testing")
            .env("AWS_SECRET_ACCESS_KEY", "testing")
            .env("AWS_REGION", "us-east-1");
        c
    }

    fn run(&self, args: &[&str]) -> Output {
        self.ropeline(args).output().unwrap()
    }

    /// `ropeline <args>` against this server through `proxy`.
    fn run_through(&self, proxy: &Proxy, args: &[&str]) -> Output {
        self.ropeline(args)
            .env("AWS_ENDPOINT", proxy.endpoint())
            .output()
            .unwrap()
    }

    /// The keys in the bucket under `prefix`, sorted.
    fn keys(&self, prefix: &str) -> Vec<String> {
        let listed = self.python(&format!(
            "print('\\n'.join(sorted(o['Key'] for o in s3.list_objects_v2(Bucket='{BUCKET}', Prefix='{prefix}').get('Contents', []))))"
        ));
        listed.lines().filter(|l| !l.is_empty()).map(str::to_string).collect()
    }
}

fn url(path: &str) -> String {
    format!("s3://{BUCKET}/{path}")
}

/// A short simulated collection, logged to `dir` (about twenty seconds on two cores).
fn collect_log(dir: &Path) -> PathBuf {
    let o = Command::new(BIN)
        .args([
            "collect",
            "--spawn-sim",
            "--actions",
            "12",
            "--seed",
            "4",
            "--width",
            "96",
            "--height",
            "96",
        ])
        .args(["--no-progress", "--reset-every", "6", "--out"])
        .arg(dir)
        .output()
        .unwrap();
    ok(o);
    let mut logs: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    assert_eq!(logs.len(), 1, "{logs:?}");
    logs.pop().unwrap()
}

fn synth(server: &S3Server, store: &str, seed: &str) -> Command {
    server.ropeline(&common::synth_args(store, "20", seed))
}

#[test]
fn a_store_on_s3_is_initialised_ingested_checked_and_trained_from() {
    let Some(server) = S3Server::start() else { return };
    let local = tempfile::tempdir().unwrap();
    let log = collect_log(&local.path().join("raw"));
    server.python(&format!(
        "s3.upload_file('{}', '{BUCKET}', 'raw/run-1.mcap')",
        log.display()
    ));

    let store = url("store");
    ok(server.run(&["--store", &store, "store", "init"]));
    let report = local.path().join("ingest.json");
    ok(server.run(&[
        "--store",
        &store,
        "ingest",
        &url("raw"),
        "--report",
        report.to_str().unwrap(),
    ]));
    let report = common::json(&report);
    assert_eq!(report["totals"]["transitions"], 12, "{report}");
    // A second ingest finds the log already in the store.
    let again = ok(server.run(&["--store", &store, "ingest", &url("raw")]));
    assert!(again.contains("1 files (0 ingested, 1 skipped"), "{again}");
    ok(server.run(&["--store", &store, "store", "check"]));

    let files = ok(server.run(&["--store", &store, "store", "files", "--table", "transitions"]));
    let files: Vec<&str> = files.lines().collect();
    assert!(
        !files.is_empty()
            && files
                .iter()
                .all(|f| f.starts_with(&format!("s3://{BUCKET}/store/transitions/"))),
        "{files:?}"
    );
    let listed = server.python(&format!(
        "print('\\n'.join(o['Key'] for o in s3.list_objects_v2(Bucket='{BUCKET}', Prefix='store/transitions/')['Contents']))"
    ));
    for f in &files {
        let key = f.trim_start_matches(&format!("s3://{BUCKET}/"));
        assert!(listed.lines().any(|l| l == key), "{key} is not in the bucket: {listed}");
    }

    // Training reads the store from the bucket; its shards and model stay local.
    ok(synth(&server, &store, "2").output().unwrap());
    let model = local.path().join("model");
    let shards = local.path().join("shards");
    ok(server.run(&[
        "--store",
        &store,
        "train",
        "--model-dir",
        model.to_str().unwrap(),
        "--shard-dir",
        shards.to_str().unwrap(),
        "--max-epochs",
        "1",
        "--batch-size",
        "8",
        "--no-baseline",
    ]));
    let card = common::json(&model.join("card.json"));
    assert!(
        card["train"]["train_pairs"].as_u64().unwrap_or(0) > 0 || card["shards"].is_object(),
        "{card}"
    );
}

#[test]
fn two_writers_committing_at_once_on_s3_both_survive() {
    let Some(server) = S3Server::start() else { return };
    let store = url("concurrent");
    ok(server.run(&["--store", &store, "store", "init"]));
    let info = |server: &S3Server| -> serde_json::Value {
        serde_json::from_str(&ok(server.run(&["--store", &store, "store", "info", "--json"]))).unwrap()
    };
    let initial = info(&server)["snapshot"].as_u64().unwrap();
    for round in 0..3 {
        let a = synth(&server, &store, &format!("{}", 10 + round)).spawn().unwrap();
        let b = synth(&server, &store, &format!("{}", 20 + round)).spawn().unwrap();
        for child in [a, b] {
            let out = child.wait_with_output().unwrap();
            ok(out);
        }
    }
    ok(server.run(&["--store", &store, "store", "check"]));
    let info = info(&server);
    // Six commits after init: none lost, none torn (store check read the latest manifest whole).
    assert_eq!(info["snapshot"].as_u64(), Some(initial + 6), "{info}");
    let episodes = info["tables"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["table"] == "episodes")
        .unwrap();
    assert_eq!(episodes["rows"], 6 * 20, "{info}");
}

#[test]
fn an_unreachable_endpoint_and_a_missing_store_are_clear_errors() {
    let Some(server) = S3Server::start() else { return };
    let store = url("refused");
    ok(server.run(&["--store", &store, "store", "init"]));
    let down = server
        .ropeline(&["--store", &store, "store", "info"])
        .env("AWS_ENDPOINT", "http://127.0.0.1:9")
        .output()
        .unwrap();
    assert!(!down.status.success());
    let text = String::from_utf8_lossy(&down.stderr);
    assert!(text.contains(&store), "the error names the store: {text}");
    let missing = server.run(&["--store", &url("nowhere"), "store", "info"]);
    assert!(!missing.status.success());
    let text = String::from_utf8_lossy(&missing.stderr);
    assert!(
        text.contains(&url("nowhere")) && text.contains("store init"),
        "the error names the store and the fix: {text}"
    );
}

#[test]
fn wrong_credentials_are_a_clear_error() {
    let Some(server) = S3Server::start_with(Auth::Checked) else {
        return;
    };
    let store = url("guarded");
    let refused = server
        .ropeline(&["--store", &store, "store", "init"])
        .env("AWS_ACCESS_KEY_ID", "not-a-key")
        .env("AWS_SECRET_ACCESS_KEY", "not-a-secret")
        .output()
        .unwrap();
    assert_eq!(refused.status.code(), Some(1), "{refused:?}");
    let text = String::from_utf8_lossy(&refused.stderr);
    assert!(
        text.contains(&store) && text.contains("InvalidAccessKeyId"),
        "the error names the store and why: {text}"
    );
}

/// No credentials: refused before any request, so nothing asks the cloud's metadata address.
#[test]
fn an_s3_store_without_credentials_is_refused_before_any_request() {
    let mut c = common::ropeline(&["--store", "s3://ropeline-test/store", "store", "info"]);
    for (key, _) in std::env::vars_os() {
        if key.to_str().is_some_and(|k| k.starts_with("AWS_")) {
            c.env_remove(key);
        }
    }
    let started = Instant::now();
    let o = c.env("AWS_ENDPOINT", "http://127.0.0.1:9").output().unwrap();
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    let text = String::from_utf8_lossy(&o.stderr);
    assert!(
        text.contains("no S3 credentials") && text.contains("AWS_ACCESS_KEY_ID"),
        "{text}"
    );
    assert!(started.elapsed() < Duration::from_secs(30), "no request was retried");
}

/// A write refused for lack of a server feature: exit 1, one message naming the store, what is
/// missing and the servers that have it, without the server's raw XML.
fn assert_refused(out: &Output, store: &str, lacking: &[&str]) {
    let text = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{text}");
    for needed in [
        store,
        "nothing was committed",
        "AWS S3",
        "MinIO",
        "Ceph RGW",
        "Cloudflare R2",
        "moto",
    ]
    .iter()
    .chain(lacking)
    {
        assert!(text.contains(needed), "the error says {needed:?}: {text}");
    }
    assert!(
        !text.contains("<Error>") && !text.contains("<?xml"),
        "no raw XML: {text}"
    );
}

/// The manifest of a fresh store, and nothing else, under `prefix`.
fn only_the_first_manifest(prefix: &str) -> Vec<String> {
    vec![format!("{prefix}_snapshots/00000000000000000000.json")]
}

#[test]
fn a_server_that_ignores_if_none_match_is_refused_before_anything_is_committed() {
    let Some(server) = S3Server::start() else { return };
    // Through a proxy that takes nothing away the store works, so what follows is the lack's doing.
    let faithful = Proxy::start(server.port, Lack::Nothing);
    let store = url("faithful");
    ok(server.run_through(&faithful, &["--store", &store, "store", "init"]));
    ok(server.run_through(&faithful, &common::synth_args(&store, "2", "1")));
    ok(server.run(&["--store", &store, "store", "check"]));

    let proxy = Proxy::start(server.port, Lack::IfNoneMatch);
    let store = url("overwriting");
    let init = server.run_through(&proxy, &["--store", &store, "store", "init"]);
    assert_refused(
        &init,
        &store,
        &["conditional puts (a PutObject", "create-if-absent copies (a copy"],
    );
    assert!(proxy.altered() > 0, "the proxy dropped If-None-Match");
    assert_eq!(
        server.keys("overwriting/"),
        Vec::<String>::new(),
        "no manifest, and the probe's objects are deleted"
    );

    // A store made on the full server, then written through the lacking one.
    ok(server.run(&["--store", &store, "store", "init"]));
    let write = server.run_through(&proxy, &common::synth_args(&store, "2", "1"));
    assert_refused(&write, &store, &["conditional puts (a PutObject"]);
    assert_eq!(server.keys("overwriting/"), only_the_first_manifest("overwriting/"));
    // The same write on the full server commits.
    ok(synth(&server, &store, "1").output().unwrap());
    let snapshots = ok(server.run(&["--store", &store, "store", "snapshots"]));
    assert_eq!(snapshots.lines().count(), 2, "{snapshots}");
}

#[test]
fn a_server_without_upload_part_copy_is_refused_at_once() {
    let Some(server) = S3Server::start() else { return };
    let proxy = Proxy::start(server.port, Lack::UploadPartCopy);
    let store = url("no-part-copy");
    let started = Instant::now();
    let init = server.run_through(&proxy, &["--store", &store, "store", "init"]);
    assert_refused(
        &init,
        &store,
        &["create-if-absent copies (the server answered 501 Not Implemented to UploadPartCopy)"],
    );
    assert_eq!(proxy.altered(), 1, "the 501 was not retried");
    assert!(started.elapsed() < Duration::from_secs(20), "{:?}", started.elapsed());
    assert_eq!(server.keys("no-part-copy/"), Vec::<String>::new());

    ok(server.run(&["--store", &store, "store", "init"]));
    let write = server.run_through(&proxy, &common::synth_args(&store, "2", "1"));
    assert_refused(&write, &store, &["501 Not Implemented to UploadPartCopy"]);
    assert_eq!(proxy.altered(), 2, "one probe per process, its 501 not retried");
    assert_eq!(server.keys("no-part-copy/"), only_the_first_manifest("no-part-copy/"));
}
