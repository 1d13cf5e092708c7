//! Newline-delimited requests with a length limit: a longer line is read
//! to its end and discarded (never buffered whole), and reported as too
//! long; the connection stays usable.

use tokio::io::{AsyncBufRead, AsyncBufReadExt};

/// One line from the client.
#[derive(Debug, PartialEq, Eq)]
pub enum Line {
    /// Its bytes, without the newline.
    Complete(Vec<u8>),
    /// It was this many bytes long, more than the limit.
    TooLong(usize),
}

/// Reads lines of at most `limit` bytes.
pub struct LineReader<R> {
    inner: R,
    limit: usize,
}

impl<R: AsyncBufRead + Unpin> LineReader<R> {
    /// Lines from `inner`.
    pub fn new(inner: R, limit: usize) -> LineReader<R> {
        LineReader { inner, limit }
    }

    /// The next line; `None` at the end of the stream (a last line without
    /// a newline is still returned).
    pub async fn next_line(&mut self) -> std::io::Result<Option<Line>> {
        let mut buf = Vec::new();
        let mut len = 0usize;
        loop {
            let chunk = self.inner.fill_buf().await?;
            if chunk.is_empty() {
                return Ok(match len {
                    0 => None,
                    n if n > self.limit => Some(Line::TooLong(n)),
                    _ => Some(Line::Complete(buf)),
                });
            }
            let (take, done) = match chunk.iter().position(|&b| b == b'\n') {
                Some(i) => (i, true),
                None => (chunk.len(), false),
            };
            if len + take <= self.limit {
                buf.extend_from_slice(&chunk[..take]);
            } else {
                buf = Vec::new();
            }
            len += take;
            self.inner.consume(take + usize::from(done));
            if done {
                return Ok(Some(if len > self.limit {
                    Line::TooLong(len)
                } else {
                    Line::Complete(buf)
                }));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn long_lines_are_skipped_and_the_next_one_read() {
        let mut input = vec![b'x'; 100];
        input.extend_from_slice(b"\nok\nlast");
        let mut r = LineReader::new(&input[..], 10);
        assert_eq!(r.next_line().await.unwrap(), Some(Line::TooLong(100)));
        assert_eq!(
            r.next_line().await.unwrap(),
            Some(Line::Complete(b"ok".to_vec()))
        );
        assert_eq!(
            r.next_line().await.unwrap(),
            Some(Line::Complete(b"last".to_vec()))
        );
        assert_eq!(r.next_line().await.unwrap(), None);
    }
}
