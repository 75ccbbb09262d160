//! An HTTP proxy on 127.0.0.1 in front of the tests' S3 server that takes away a feature the
//! store's commit needs, as some S3-compatible servers lack it (npm's `s3rver`, for one, ignores
//! `If-None-Match` and answers UploadPartCopy with 501). One request per connection: each is
//! forwarded with `Connection: close`, and its answer relayed with the same.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// What the proxy takes away.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lack {
    /// Nothing: every request and answer passes unchanged (but for `Connection`).
    Nothing,
    /// Conditional writes: `If-None-Match` is dropped from every request, so a create-if-absent
    /// put or multipart completion silently overwrites.
    IfNoneMatch,
    /// Copies into a multipart upload: UploadPartCopy (a PUT with `x-amz-copy-source` and a
    /// `partNumber`) is answered 501 Not Implemented, with the XML error such servers send.
    UploadPartCopy,
}

/// The proxy, listening until dropped.
pub struct Proxy {
    pub port: u16,
    altered: Arc<AtomicUsize>,
    stop: Arc<AtomicBool>,
}

impl Proxy {
    /// A proxy on a free loopback port forwarding to the server on `upstream`, also of loopback.
    pub fn start(upstream: u16, lack: Lack) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").expect("bind the proxy");
        let port = listener.local_addr().unwrap().port();
        let altered = Arc::new(AtomicUsize::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let (count, stopped) = (altered.clone(), stop.clone());
        std::thread::spawn(move || {
            for client in listener.incoming() {
                if stopped.load(Ordering::SeqCst) {
                    break;
                }
                let Ok(client) = client else { continue };
                let count = count.clone();
                std::thread::spawn(move || {
                    if let Err(e) = serve(client, upstream, lack, &count) {
                        eprintln!("proxy: {e}");
                    }
                });
            }
        });
        Self { port, altered, stop }
    }

    pub fn endpoint(&self) -> String {
        format!("http://127.0.0.1:{}", self.port)
    }

    /// How many requests had a header dropped or were answered 501 by the proxy.
    pub fn altered(&self) -> usize {
        self.altered.load(Ordering::SeqCst)
    }
}

impl Drop for Proxy {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        // Wakes the accepting thread, which then sees the flag.
        let _ = TcpStream::connect(("127.0.0.1", self.port));
    }
}

const NOT_IMPLEMENTED_BODY: &str = "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<Error><Code>NotImplemented</Code>\
<Message>A header you provided implies functionality that is not implemented.</Message></Error>";

fn serve(client: TcpStream, upstream: u16, lack: Lack, altered: &AtomicUsize) -> std::io::Result<()> {
    let mut from_client = BufReader::new(client.try_clone()?);
    let mut to_client = client;
    let mut request_line = String::new();
    if from_client.read_line(&mut request_line)? == 0 {
        return Ok(());
    }
    let mut headers = read_headers(&mut from_client)?;
    let body = read_body(&mut from_client, &headers)?;
    let mut parts = request_line.split_whitespace();
    let (method, target) = (parts.next().unwrap_or_default(), parts.next().unwrap_or_default());
    let query = target.split_once('?').map(|(_, q)| q).unwrap_or_default();
    let has = |headers: &[(String, String)], name: &str| headers.iter().any(|(k, _)| k.eq_ignore_ascii_case(name));

    if lack == Lack::UploadPartCopy
        && method == "PUT"
        && has(&headers, "x-amz-copy-source")
        && query.split('&').any(|kv| kv.starts_with("partNumber="))
    {
        altered.fetch_add(1, Ordering::SeqCst);
        let answer = format!(
            "HTTP/1.1 501 Not Implemented\r\nContent-Type: application/xml\r\nContent-Length: {}\r\n\
             Connection: close\r\n\r\n{NOT_IMPLEMENTED_BODY}",
            NOT_IMPLEMENTED_BODY.len()
        );
        to_client.write_all(answer.as_bytes())?;
        return to_client.shutdown(Shutdown::Both);
    }
    if lack == Lack::IfNoneMatch && has(&headers, "if-none-match") {
        altered.fetch_add(1, Ordering::SeqCst);
        headers.retain(|(k, _)| !k.eq_ignore_ascii_case("if-none-match"));
    }
    headers.retain(|(k, _)| !k.eq_ignore_ascii_case("connection"));
    headers.push(("Connection".into(), "close".into()));

    let mut server = TcpStream::connect(("127.0.0.1", upstream))?;
    let mut head = request_line;
    for (k, v) in &headers {
        head.push_str(&format!("{k}: {v}\r\n"));
    }
    head.push_str("\r\n");
    server.write_all(head.as_bytes())?;
    server.write_all(&body)?;
    // The server closes the connection after its answer (the request said `Connection: close`).
    let mut answer = Vec::new();
    server.read_to_end(&mut answer)?;
    to_client.write_all(&close_after(&answer))?;
    to_client.shutdown(Shutdown::Both)
}

fn read_headers(from: &mut impl BufRead) -> std::io::Result<Vec<(String, String)>> {
    let mut headers = Vec::new();
    loop {
        let mut line = String::new();
        if from.read_line(&mut line)? == 0 {
            return Err(std::io::Error::new(
                std::io::ErrorKind::UnexpectedEof,
                "request headers cut short",
            ));
        }
        let line = line.trim_end();
        if line.is_empty() {
            return Ok(headers);
        }
        if let Some((k, v)) = line.split_once(':') {
            headers.push((k.trim().to_string(), v.trim().to_string()));
        }
    }
}

/// The request's body as sent: `Content-Length` bytes, or the chunks with their framing.
fn read_body(from: &mut impl BufRead, headers: &[(String, String)]) -> std::io::Result<Vec<u8>> {
    let value = |name: &str| {
        headers
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(name))
            .map(|(_, v)| v.as_str())
    };
    if value("transfer-encoding").is_some_and(|v| v.eq_ignore_ascii_case("chunked")) {
        let mut raw = Vec::new();
        loop {
            let mut size_line = String::new();
            from.read_line(&mut size_line)?;
            raw.extend_from_slice(size_line.as_bytes());
            let hex = size_line.trim().split(';').next().unwrap_or_default();
            let size = usize::from_str_radix(hex, 16).map_err(|e| {
                std::io::Error::new(std::io::ErrorKind::InvalidData, format!("chunk size {hex:?}: {e}"))
            })?;
            let mut chunk = vec![0; size + 2];
            from.read_exact(&mut chunk)?;
            raw.extend_from_slice(&chunk);
            if size == 0 {
                return Ok(raw);
            }
        }
    }
    let length = value("content-length").and_then(|v| v.parse().ok()).unwrap_or(0);
    let mut body = vec![0; length];
    from.read_exact(&mut body)?;
    Ok(body)
}

/// The server's answer with `Connection: close` in place of its own `Connection` header.
fn close_after(answer: &[u8]) -> Vec<u8> {
    let Some(end) = answer.windows(4).position(|w| w == b"\r\n\r\n") else {
        return answer.to_vec();
    };
    let head = String::from_utf8_lossy(&answer[..end]);
    let mut out = String::new();
    for line in head.split("\r\n") {
        if !line.to_ascii_lowercase().starts_with("connection:") {
            out.push_str(line);
            out.push_str("\r\n");
        }
    }
    out.push_str("Connection: close\r\n\r\n");
    let mut bytes = out.into_bytes();
    bytes.extend_from_slice(&answer[end + 4..]);
    bytes
}
