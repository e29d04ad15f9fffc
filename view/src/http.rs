//! Just enough HTTP/1.1 for one page and one event stream: a request line,
//! headers that are read and ignored, and responses that close the
//! connection (so no keep-alive or chunking is needed).

use std::io::{self, Read, Write};
use std::net::TcpStream;
use std::time::Instant;

/// Requests are a line and a few headers; anything longer is not a browser.
const MAX_REQUEST_BYTES: usize = 16 * 1024;

pub struct Request {
    pub method: String,
    pub path: String,
    pub query: String,
}

impl Request {
    /// The value of `key` in the query string (no percent-decoding: the page
    /// only sends numbers).
    pub fn query(&self, key: &str) -> Option<&str> {
        self.query
            .split('&')
            .filter_map(|pair| pair.split_once('='))
            .find(|(k, _)| *k == key)
            .map(|(_, v)| v)
    }
}

/// Reads up to the blank line that ends the headers, all of it before
/// `deadline`: a per-read timeout alone would let a client that trickles a
/// byte at a time hold the connection for as long as it likes. A malformed
/// request is an `InvalidData` error, a late one `TimedOut`.
pub fn read_request(stream: &mut TcpStream, deadline: Instant) -> io::Result<Request> {
    let mut buffer = Vec::with_capacity(1024);
    let mut chunk = [0u8; 1024];
    while !buffer.windows(4).any(|w| w == b"\r\n\r\n") {
        if buffer.len() > MAX_REQUEST_BYTES {
            return Err(io::Error::new(
                io::ErrorKind::InvalidData,
                "request too long",
            ));
        }
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(io::Error::new(
                io::ErrorKind::TimedOut,
                "request not complete in time",
            ));
        }
        stream.set_read_timeout(Some(left))?;
        let n = stream.read(&mut chunk)?;
        if n == 0 {
            return Err(io::Error::new(
                io::ErrorKind::UnexpectedEof,
                "closed before the request ended",
            ));
        }
        buffer.extend_from_slice(&chunk[..n]);
    }
    parse_request_line(&buffer)
}

fn parse_request_line(buffer: &[u8]) -> io::Result<Request> {
    let invalid = || io::Error::new(io::ErrorKind::InvalidData, "malformed request line");
    let text = std::str::from_utf8(buffer).map_err(|_| invalid())?;
    let line = text.lines().next().ok_or_else(invalid)?;
    let mut parts = line.split(' ');
    let (Some(method), Some(target), Some(version), None) =
        (parts.next(), parts.next(), parts.next(), parts.next())
    else {
        return Err(invalid());
    };
    if !version.starts_with("HTTP/1.") || !target.starts_with('/') {
        return Err(invalid());
    }
    let (path, query) = target.split_once('?').unwrap_or((target, ""));
    Ok(Request {
        method: method.to_string(),
        path: path.to_string(),
        query: query.to_string(),
    })
}

fn reason(status: u16) -> &'static str {
    match status {
        200 => "OK",
        400 => "Bad Request",
        404 => "Not Found",
        405 => "Method Not Allowed",
        503 => "Service Unavailable",
        _ => "Unknown",
    }
}

pub fn respond(
    stream: &mut TcpStream,
    status: u16,
    content_type: &str,
    body: &[u8],
) -> io::Result<()> {
    let allow = if status == 405 { "Allow: GET\r\n" } else { "" };
    write!(
        stream,
        "HTTP/1.1 {status} {}\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\n\
         Cache-Control: no-cache\r\n{allow}Connection: close\r\n\r\n",
        reason(status),
        body.len()
    )?;
    stream.write_all(body)?;
    stream.flush()
}

/// The head of an SSE response; the body runs until the connection closes.
pub fn start_event_stream(stream: &mut TcpStream) -> io::Result<()> {
    // `retry` makes the browser reconnect quickly after a restart of the run.
    stream.write_all(
        b"HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nCache-Control: no-cache\r\n\
          Connection: close\r\n\r\nretry: 1000\n\n",
    )?;
    stream.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn request_line_splits_path_and_query() {
        let r = parse_request_line(b"GET /events?focus=3&x=1 HTTP/1.1\r\nHost: a\r\n\r\n").unwrap();
        assert_eq!(r.method, "GET");
        assert_eq!(r.path, "/events");
        assert_eq!(r.query("focus"), Some("3"));
        assert_eq!(r.query("y"), None);
    }

    #[test]
    fn malformed_request_lines_are_invalid_data() {
        for bad in [
            &b"GET\r\n\r\n"[..],
            b"GET / HTTP/1.1 extra\r\n\r\n",
            b"GET nopath HTTP/1.1\r\n\r\n",
            b"GET / SPDY/3\r\n\r\n",
            b"\xff\xfe / HTTP/1.1\r\n\r\n",
        ] {
            let e = parse_request_line(bad).err().expect("should be rejected");
            assert_eq!(e.kind(), io::ErrorKind::InvalidData);
        }
    }
}

/// Property tests of the request parser: any bytes are a request or
/// `InvalidData`, never a panic; what parses has a path that starts at `/`.
#[cfg(test)]
mod properties {
    use super::*;
    use proptest::prelude::*;

    fn head() -> impl Strategy<Value = Vec<u8>> {
        let piece = prop_oneof![
            prop::sample::select(vec![
                "GET", "POST", " ", "/", "/events", "?focus=", "&", "=", "HTTP/1.1", "HTTP/2",
                "\r\n", "\r\n\r\n", "Host: x", "\u{0}", "é",
            ])
            .prop_map(|s| s.as_bytes().to_vec()),
            prop::collection::vec(any::<u8>(), 0..8),
        ];
        prop::collection::vec(piece, 0..10).prop_map(|p| p.concat())
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 10_000, failure_persistence: None, ..ProptestConfig::default() })]

        #[test]
        fn request_lines_parse_or_are_invalid_data(bytes in head()) {
            match parse_request_line(&bytes) {
                Ok(r) => {
                    prop_assert!(r.path.starts_with('/'));
                    prop_assert!(!r.method.contains(' ') && !r.path.contains('?'));
                    let _ = r.query("focus");
                }
                Err(e) => prop_assert_eq!(e.kind(), io::ErrorKind::InvalidData),
            }
        }
    }
}
