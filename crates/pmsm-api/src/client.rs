//! A blocking client of the control socket, for `pmsmctl` and tests.

use crate::error::RequestError;
use crate::reply::{Reply, ServerMessage, Status};
use crate::request::{Action, Request};
use crate::telemetry::{Field, TelemetryWindow};
use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Why a client call failed.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// No daemon listens on the path.
    #[error(
        "cannot reach pmsmd at {path}: {source} (start it with `pmsmd`, or pass --socket PATH / set PMSMD_SOCKET)"
    )]
    Unreachable {
        /// The socket path tried.
        path: PathBuf,
        /// The connect error.
        source: std::io::Error,
    },
    /// The connection broke or timed out.
    #[error("control socket: {0}")]
    Io(#[from] std::io::Error),
    /// The daemon closed the connection.
    #[error("pmsmd closed the connection")]
    Closed,
    /// A line from the daemon that is not a [`ServerMessage`].
    #[error("unreadable message from pmsmd: {0}")]
    Protocol(String),
    /// The daemon refused the request.
    #[error("refused ({:?}): {}", .0.code, .0.reason)]
    Refused(RequestError),
}

/// One connection to the daemon. Requests get ids 1, 2, ... unless given.
pub struct Client {
    reader: BufReader<UnixStream>,
    writer: UnixStream,
    next_id: u64,
    /// Telemetry that arrived while waiting for a reply.
    pending: VecDeque<TelemetryWindow>,
}

impl Client {
    /// Connects to the daemon at `path`; replies are waited for at most
    /// `timeout` (None: forever).
    pub fn connect(path: &Path, timeout: Option<Duration>) -> Result<Client, ClientError> {
        let stream = UnixStream::connect(path).map_err(|source| ClientError::Unreachable {
            path: path.to_path_buf(),
            source,
        })?;
        stream.set_read_timeout(timeout)?;
        let writer = stream.try_clone()?;
        Ok(Client {
            reader: BufReader::new(stream),
            writer,
            next_id: 1,
            pending: VecDeque::new(),
        })
    }

    /// Changes the reply timeout.
    pub fn set_timeout(&mut self, timeout: Option<Duration>) -> Result<(), ClientError> {
        self.reader.get_ref().set_read_timeout(timeout)?;
        Ok(())
    }

    /// Sends `action` with a fresh id and waits for its reply; a refusal is
    /// [`ClientError::Refused`].
    pub fn request(&mut self, action: Action) -> Result<Reply, ClientError> {
        let id = self.next_id;
        self.next_id += 1;
        self.request_with_id(Request {
            id: Some(id),
            action,
        })?
        .into_result()
        .map_err(ClientError::Refused)
    }

    /// Sends `request` as it is and returns its reply, ok or not.
    pub fn request_with_id(&mut self, request: Request) -> Result<Reply, ClientError> {
        self.exchange(request, None)
    }

    /// [`Client::request`], but the reply must come by `deadline` even while
    /// telemetry keeps arriving on a subscribed connection (which the read
    /// timeout alone cannot bound): else [`ClientError::Io`] of kind
    /// `TimedOut`.
    pub fn request_by(&mut self, action: Action, deadline: Instant) -> Result<Reply, ClientError> {
        let id = self.next_id;
        self.next_id += 1;
        self.exchange(
            Request {
                id: Some(id),
                action,
            },
            Some(deadline),
        )?
        .into_result()
        .map_err(ClientError::Refused)
    }

    fn exchange(
        &mut self,
        request: Request,
        deadline: Option<Instant>,
    ) -> Result<Reply, ClientError> {
        let mut line =
            serde_json::to_string(&request).map_err(|e| ClientError::Protocol(e.to_string()))?;
        line.push('\n');
        self.send_raw(line.as_bytes())?;
        loop {
            if deadline.is_some_and(|d| Instant::now() >= d) {
                return Err(ClientError::Io(std::io::Error::new(
                    std::io::ErrorKind::TimedOut,
                    "no reply from pmsmd by the deadline",
                )));
            }
            match self.read_message()? {
                ServerMessage::Reply(r) => return Ok(r),
                ServerMessage::Telemetry(t) => self.pending.push_back(t),
            }
        }
    }

    /// Writes bytes as they are (tests send malformed lines with it).
    pub fn send_raw(&mut self, bytes: &[u8]) -> Result<(), ClientError> {
        self.writer.write_all(bytes)?;
        Ok(())
    }

    /// Reads the next line from the daemon.
    pub fn read_message(&mut self) -> Result<ServerMessage, ClientError> {
        let mut line = String::new();
        if self.reader.read_line(&mut line)? == 0 {
            return Err(ClientError::Closed);
        }
        serde_json::from_str(line.trim_end())
            .map_err(|e| ClientError::Protocol(format!("{e}: {}", line.trim_end())))
    }

    /// The daemon's status.
    pub fn status(&mut self) -> Result<Status, ClientError> {
        let reply = self.request(Action::Status)?;
        reply
            .body
            .status
            .map(|s| *s)
            .ok_or_else(|| ClientError::Protocol("status reply without a status".into()))
    }

    /// Subscribes this connection to telemetry at `rate_hz`.
    pub fn subscribe(
        mut self,
        rate_hz: f64,
        fields: Option<Vec<Field>>,
    ) -> Result<Subscription, ClientError> {
        self.request(Action::Subscribe { rate_hz, fields })?;
        Ok(Subscription { client: self })
    }
}

/// A subscribed connection: an iterator of telemetry windows.
pub struct Subscription {
    client: Client,
}

impl Subscription {
    /// The next window (blocks up to the connection's timeout).
    pub fn next_window(&mut self) -> Result<TelemetryWindow, ClientError> {
        if let Some(t) = self.client.pending.pop_front() {
            return Ok(t);
        }
        match self.client.read_message()? {
            ServerMessage::Telemetry(t) => Ok(t),
            ServerMessage::Reply(r) => Err(ClientError::Protocol(format!(
                "unexpected reply on a subscription: {r:?}"
            ))),
        }
    }

    /// The connection, for requests between windows (telemetry that
    /// arrives meanwhile is kept for [`Subscription::next_window`]).
    pub fn client(&mut self) -> &mut Client {
        &mut self.client
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::telemetry::TelemetryWindow;

    /// A connected client and the daemon's end of its socket.
    fn pair() -> (Client, UnixStream) {
        let (ours, theirs) = UnixStream::pair().unwrap();
        ours.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let writer = ours.try_clone().unwrap();
        let client = Client {
            reader: BufReader::new(ours),
            writer,
            next_id: 1,
            pending: VecDeque::new(),
        };
        (client, theirs)
    }

    #[test]
    fn request_by_gives_up_while_telemetry_keeps_coming() {
        let (mut client, mut daemon) = pair();
        let line = serde_json::to_string(&ServerMessage::Telemetry(TelemetryWindow {
            seq: 0,
            period: 1,
            t_s: 5e-5,
            samples: 1,
            lost: 0,
            loop_dropped: 0,
            state: "running".into(),
            fault_code: 0,
            active_mask: None,
            latched_mask: None,
            warnings_mask: None,
            first_fault: None,
            last_command_id: None,
            values: Default::default(),
        }))
        .unwrap()
            + "\n";
        let streamer = std::thread::spawn(move || {
            // Telemetry, never a reply, until the client hangs up.
            while daemon.write_all(line.as_bytes()).is_ok() {
                std::thread::sleep(Duration::from_millis(5));
            }
        });
        let deadline = Instant::now() + Duration::from_millis(200);
        match client.request_by(Action::Status, deadline) {
            Err(ClientError::Io(e)) => assert_eq!(e.kind(), std::io::ErrorKind::TimedOut),
            other => panic!("expected a timeout, got {other:?}"),
        }
        assert!(Instant::now() < deadline + Duration::from_secs(1));
        // What arrived meanwhile is kept for the subscription.
        assert!(!client.pending.is_empty());
        drop(client);
        streamer.join().unwrap();
    }
}
