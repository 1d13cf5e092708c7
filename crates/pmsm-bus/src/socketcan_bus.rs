//! The SocketCAN backend: one raw CAN socket per node.
//!
//! The socket is nonblocking; `recv_deadline` waits in `ppoll` with the
//! remaining time (nanosecond resolution, a 50 us period needs it). Kernel
//! acceptance filters make each node read only its ids, and only classical
//! 11-bit data frames; anything else that still arrives is counted and
//! skipped.
//!
//! Bus conditions are typed: the socket subscribes to the error frames of
//! bus-off, controller problems (error-warning, error-passive, back to
//! error-active, controller overflow) and restarts, and decodes them into
//! [`BusEvents`]; ENETDOWN/ENXIO/ENODEV become
//! [`BusError::InterfaceDown`], ENOBUFS [`BusError::TxOverrun`]. Frames
//! are read with `recvmsg` into stack buffers, so that the socket's drop
//! counter (`SO_RXQ_OVFL`, the frames the kernel lost because the receive
//! queue was full) and the frame's arrival stamp (`SO_TIMESTAMPNS`, taken
//! when the kernel queued it: on vcan, the sender's write) come with them,
//! allocation-free.

use crate::events::{err, HealthTracker};
use crate::{
    check_interface_name, decode_error_frame, validate_frame, BusCondition, BusError, BusEvents,
    BusMedium, BusStats, CanBus, IdFilter, RawFrame,
};
use socketcan::{
    CanAddr, CanDataFrame, CanFilter, CanSocket, EmbeddedFrame, Socket, SocketOptions, StandardId,
};
use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::time::Instant;

/// Most acceptance filters a CAN_RAW socket takes (the kernel's
/// CAN_RAW_FILTER_MAX).
pub const MAX_SOCKET_FILTERS: usize = 512;

/// A node on a real (or virtual) CAN interface.
pub struct SocketCanBus {
    socket: CanSocket,
    ifname: String,
    medium: BusMedium,
    stats: BusStats,
    health: HealthTracker,
    /// The socket's cumulative drop count at the last frame that carried it.
    kernel_drops_seen: u32,
    /// The kernel's stamp (`CLOCK_REALTIME`) of the last data frame
    /// received, turned into an instant only when asked for: the loop, which
    /// never asks, pays no clock reads for it.
    last_stamp: Option<libc::timespec>,
}

/// `SO_RXQ_OVFL` (asm-generic/socket.h: every architecture this runs on
/// but mips, parisc and sparc). Not exported by `libc` for Linux.
const SO_RXQ_OVFL: libc::c_int = 40;

/// What one `recvmsg` gave.
enum Received {
    /// A kernel CAN frame, with the socket's drop counter and its arrival
    /// stamp if they came along.
    Frame(libc::can_frame, Option<u32>, Option<libc::timespec>),
    /// A datagram that is not a classical CAN frame (truncated or of
    /// another size).
    Malformed(Option<u32>),
}

/// What a received message's ancillary data carried.
#[derive(Default)]
struct Ancillary {
    /// The socket's cumulative drop counter.
    drops: Option<u32>,
    /// When the kernel queued the frame, on `CLOCK_REALTIME`.
    stamp: Option<libc::timespec>,
}

/// The drop counter and the arrival stamp in a received message's
/// ancillary data, if any.
fn ancillary(msg: &libc::msghdr) -> Ancillary {
    let mut found = Ancillary::default();
    // SAFETY: `msg` was filled by recvmsg; the CMSG macros walk its
    // control buffer within `msg_controllen`.
    unsafe {
        let mut cmsg = libc::CMSG_FIRSTHDR(msg);
        while !cmsg.is_null() {
            if (*cmsg).cmsg_level == libc::SOL_SOCKET {
                let data = libc::CMSG_DATA(cmsg);
                match (*cmsg).cmsg_type {
                    SO_RXQ_OVFL => {
                        found.drops = Some(std::ptr::read_unaligned(data as *const u32));
                    }
                    libc::SCM_TIMESTAMPNS => {
                        found.stamp = Some(std::ptr::read_unaligned(data as *const libc::timespec));
                    }
                    _ => {}
                }
            }
            cmsg = libc::CMSG_NXTHDR(msg, cmsg);
        }
    }
    found
}

/// The instant on this process's monotonic clock of a `CLOCK_REALTIME`
/// stamp in the past: the stamp's age, read off the realtime clock now,
/// taken back from `Instant::now()` (the two clocks tick alike; a step of
/// the realtime clock between the frame's arrival and this call is the
/// only error, and a stamp "in the future" is taken as now).
fn arrival_of(stamp: &libc::timespec) -> Option<Instant> {
    let mut now = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid clock id and a valid timespec to fill.
    if unsafe { libc::clock_gettime(libc::CLOCK_REALTIME, &mut now) } != 0 {
        return None;
    }
    let mono_now = Instant::now();
    let ns = |t: &libc::timespec| i128::from(t.tv_sec) * 1_000_000_000 + i128::from(t.tv_nsec);
    let age_ns = (ns(&now) - ns(stamp)).max(0);
    let age = std::time::Duration::from_nanos(u64::try_from(age_ns).unwrap_or(u64::MAX));
    mono_now.checked_sub(age)
}

/// One `recvmsg` on a nonblocking CAN socket, into stack buffers.
fn recv_frame(fd: libc::c_int) -> io::Result<Received> {
    let mut frame = socketcan::frame::can_frame_default();
    let frame_size = std::mem::size_of::<libc::can_frame>();
    let mut iov = libc::iovec {
        iov_base: (&mut frame as *mut libc::can_frame).cast(),
        iov_len: frame_size,
    };
    // Room for a u32 and a timespec control message, 8-byte aligned.
    let mut control = [0u64; 12];
    // SAFETY: an all-zero msghdr is a valid empty header.
    let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
    msg.msg_iov = &mut iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control.as_mut_ptr().cast();
    msg.msg_controllen = std::mem::size_of_val(&control) as _;
    // SAFETY: the header points at live stack buffers of the sizes given.
    let n = unsafe { libc::recvmsg(fd, &mut msg, 0) };
    if n < 0 {
        return Err(io::Error::last_os_error());
    }
    let found = ancillary(&msg);
    if n as usize != frame_size || msg.msg_flags & libc::MSG_TRUNC != 0 {
        return Ok(Received::Malformed(found.drops));
    }
    Ok(Received::Frame(frame, found.drops, found.stamp))
}

/// An errno that means the interface is down or gone.
fn is_interface_down(e: &io::Error) -> bool {
    matches!(
        e.raw_os_error(),
        Some(libc::ENETDOWN) | Some(libc::ENXIO) | Some(libc::ENODEV)
    )
}

impl std::fmt::Debug for SocketCanBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SocketCanBus")
            .field("ifname", &self.ifname)
            .field("fd", &self.socket.as_raw_fd())
            .finish()
    }
}

/// The interface's bit rate as its kernel driver reports it (one netlink
/// query, at open): a vcan reports none.
fn interface_medium(ifname: &str) -> BusMedium {
    medium_of_query(socketcan::CanInterface::open(ifname).and_then(|i| i.bit_rate()))
}

fn medium_of_query<E>(bitrate: Result<Option<u32>, E>) -> BusMedium {
    match bitrate {
        Ok(bitrate_bps) => BusMedium::SocketCan { bitrate_bps },
        Err(_) => BusMedium::SocketCanUnreadable,
    }
}

/// Link type of CAN interfaces (`ARPHRD_CAN` in linux/if_arp.h), vcan
/// and vxcan included.
const ARPHRD_CAN: u32 = 280;

/// Refuses an existing interface that is not CAN, by the link type the
/// kernel shows in sysfs; says nothing when sysfs does not know the name
/// (the open reports a missing interface) or cannot be read.
fn check_is_can(ifname: &str) -> Result<(), BusError> {
    let path = format!("/sys/class/net/{ifname}/type");
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(());
    };
    match text.trim().parse::<u32>() {
        Ok(ARPHRD_CAN) | Err(_) => Ok(()),
        Ok(link_type) => Err(BusError::NotCanInterface {
            ifname: ifname.to_owned(),
            link_type,
        }),
    }
}

/// Turns an error of binding the socket into what it means: the
/// interface was found by name just before, so ENODEV here is the kernel
/// refusing a device that is not CAN.
fn bind_error(ifname: &str, e: io::Error) -> BusError {
    match e.raw_os_error() {
        Some(libc::ENODEV) => BusError::NotCanInterface {
            ifname: ifname.to_owned(),
            link_type: 0,
        },
        _ => open_error(ifname, e),
    }
}

/// Turns an error of opening or binding the socket into what it means.
fn open_error(ifname: &str, e: io::Error) -> BusError {
    match e.raw_os_error() {
        Some(libc::ENODEV) => BusError::InterfaceNotFound {
            ifname: ifname.to_owned(),
        },
        Some(libc::EAFNOSUPPORT) | Some(libc::EPROTONOSUPPORT) => BusError::CanUnsupported {
            ifname: ifname.to_owned(),
        },
        _ => BusError::io("opening the CAN socket", e),
    }
}

/// The kernel filter of one [`IdFilter`]: the same id/mask test on the 11
/// id bits, plus the EFF and RTR flags in the mask (both must be clear), so
/// extended and remote frames never reach us.
fn kernel_filter(f: &IdFilter) -> CanFilter {
    let sff = pmsm_protocol::raw::MAX_STANDARD_ID;
    CanFilter::new(
        u32::from(f.id & f.mask & sff),
        u32::from(f.mask & sff) | libc::CAN_EFF_FLAG | libc::CAN_RTR_FLAG,
    )
}

/// The kernel filter list of a set of [`IdFilter`]s. A filter that wants
/// id bits above the 11th can match no standard frame: it is left out (the
/// kernel would instead drop those bits from an SFF filter's mask and
/// accept everything). An empty list makes the kernel deliver nothing.
fn kernel_filters(filters: &[IdFilter]) -> Vec<CanFilter> {
    if filters.is_empty() {
        return vec![kernel_filter(&IdFilter::ACCEPT_ALL)];
    }
    let sff = pmsm_protocol::raw::MAX_STANDARD_ID;
    filters
        .iter()
        .filter(|f| f.id & f.mask & !sff == 0)
        .map(kernel_filter)
        .collect()
}

/// A classical 11-bit data frame from a kernel frame; `None` for extended,
/// remote and error frames and for a length above 8.
pub(crate) fn classical_from_raw(raw: &libc::can_frame) -> Option<RawFrame> {
    if raw.can_id & (libc::CAN_EFF_FLAG | libc::CAN_RTR_FLAG | libc::CAN_ERR_FLAG) != 0 {
        return None;
    }
    let len = raw.can_dlc;
    if len > 8 {
        return None;
    }
    let mut data = [0u8; 8];
    data[..usize::from(len)].copy_from_slice(&raw.data[..usize::from(len)]);
    Some(RawFrame {
        id: (raw.can_id & libc::CAN_SFF_MASK) as u16,
        len,
        data,
    })
}

/// A raw CAN socket, nonblocking and close-on-exec, not bound yet.
fn unbound_can_socket() -> io::Result<CanSocket> {
    // SAFETY: plain socket(2); the descriptor is owned right away.
    let fd = unsafe {
        libc::socket(
            libc::PF_CAN,
            libc::SOCK_RAW | libc::SOCK_NONBLOCK | libc::SOCK_CLOEXEC,
            libc::CAN_RAW,
        )
    };
    if fd < 0 {
        return Err(io::Error::last_os_error());
    }
    // SAFETY: `fd` is a fresh descriptor nobody else owns.
    let owned = unsafe { OwnedFd::from_raw_fd(fd) };
    Ok(CanSocket::from(owned))
}

fn is_would_block(e: &io::Error) -> bool {
    e.kind() == io::ErrorKind::WouldBlock
}

impl SocketCanBus {
    /// Opens a raw CAN socket on `ifname` that reads the frames `filters`
    /// accept (an empty slice accepts all; [`IdFilter::ACCEPT_NONE`] none)
    /// and never its own.
    pub fn open(ifname: &str, filters: &[IdFilter]) -> Result<SocketCanBus, BusError> {
        check_interface_name(ifname)?;
        check_is_can(ifname)?;
        if filters.len() > MAX_SOCKET_FILTERS {
            return Err(BusError::TooManyFilters {
                count: filters.len(),
                max: MAX_SOCKET_FILTERS,
            });
        }
        let addr = CanAddr::from_iface(ifname).map_err(|e| open_error(ifname, e))?;
        let socket = unbound_can_socket().map_err(|e| open_error(ifname, e))?;
        // Filters go on before bind: a bound socket with the default
        // accept-all filter would queue foreign frames in between.
        socket
            .set_filters(&kernel_filters(filters))
            .map_err(|e| BusError::io("setting acceptance filters", e))?;
        socket
            .set_error_filter(err::SUBSCRIBED)
            .map_err(|e| BusError::io("subscribing to error frames", e))?;
        enable_drop_counter(socket.as_raw_fd())
            .map_err(|e| BusError::io("enabling SO_RXQ_OVFL", e))?;
        enable_arrival_stamps(socket.as_raw_fd())
            .map_err(|e| BusError::io("enabling SO_TIMESTAMPNS", e))?;
        socket
            .set_recv_own_msgs(false)
            .map_err(|e| BusError::io("disabling own messages", e))?;
        socket
            .as_raw_socket()
            .bind(&addr.into_sock_addr())
            .map_err(|e| bind_error(ifname, e))?;
        Ok(SocketCanBus {
            socket,
            ifname: ifname.to_owned(),
            medium: interface_medium(ifname),
            stats: BusStats::default(),
            health: HealthTracker::default(),
            kernel_drops_seen: 0,
            last_stamp: None,
        })
    }

    /// Counts the frames the kernel dropped since the last report.
    fn note_drop_counter(&mut self, drops: Option<u32>) {
        let Some(total) = drops else { return };
        let new = total.wrapping_sub(self.kernel_drops_seen);
        self.kernel_drops_seen = total;
        if new > 0 {
            self.stats.rx_queue_full_drops += u64::from(new);
            self.health
                .raise(BusEvents::RX_QUEUE_OVERFLOW, &mut self.stats);
        }
    }

    /// The typed error of a failed send or receive, counted.
    fn os_error(&mut self, context: &'static str, e: io::Error) -> BusError {
        self.stats.io_errors += 1;
        if is_interface_down(&e) {
            self.stats.interface_down_errors += 1;
            self.health
                .raise(BusEvents::INTERFACE_DOWN, &mut self.stats);
            return BusError::InterfaceDown {
                errno: e.raw_os_error().unwrap_or(libc::ENETDOWN),
            };
        }
        if e.raw_os_error() == Some(libc::ENOBUFS) {
            self.stats.tx_overruns += 1;
            self.health.raise(BusEvents::TX_OVERRUN, &mut self.stats);
            return BusError::TxOverrun;
        }
        BusError::io(context, e)
    }

    /// The interface this node is on.
    pub fn ifname(&self) -> &str {
        &self.ifname
    }

    /// Waits until the socket is readable or `deadline` passes; `true` if
    /// it may be readable.
    fn wait_readable(&mut self, deadline: Instant) -> Result<bool, BusError> {
        loop {
            let remaining = deadline.saturating_duration_since(Instant::now());
            if remaining.is_zero() {
                return Ok(false);
            }
            let timeout = libc::timespec {
                tv_sec: remaining.as_secs().min(i64::MAX as u64) as libc::time_t,
                tv_nsec: libc::c_long::from(remaining.subsec_nanos() as i32),
            };
            let mut fds = libc::pollfd {
                fd: self.socket.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            };
            // SAFETY: one valid pollfd, a valid timespec, no signal mask.
            let ready = unsafe { libc::ppoll(&mut fds, 1, &timeout, std::ptr::null()) };
            if ready < 0 {
                let e = io::Error::last_os_error();
                if e.kind() == io::ErrorKind::Interrupted {
                    continue;
                }
                self.stats.io_errors += 1;
                return Err(BusError::io("waiting for a frame", e));
            }
            if fds.revents & libc::POLLNVAL != 0 {
                return Err(BusError::Closed);
            }
            // POLLERR: the following read reports the socket's error.
            return Ok(ready > 0);
        }
    }
}

impl CanBus for SocketCanBus {
    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        validate_frame(frame)?;
        let invalid = || BusError::InvalidFrame {
            id: frame.id,
            len: frame.len,
        };
        let id = StandardId::new(frame.id).ok_or_else(invalid)?;
        let data = CanDataFrame::new(id, frame.payload()).ok_or_else(invalid)?;
        loop {
            match self.socket.write_frame(&data) {
                Ok(()) => break,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) if is_would_block(&e) => {
                    self.stats.tx_queue_full += 1;
                    return Err(BusError::QueueFull);
                }
                Err(e) => return Err(self.os_error("sending a frame", e)),
            }
        }
        self.health.traffic_ok();
        self.stats.frames_sent += 1;
        self.stats.bits_sent += u64::from(crate::frame_bits(frame));
        Ok(())
    }

    fn medium(&self) -> BusMedium {
        self.medium
    }

    fn try_recv(&mut self) -> Result<Option<RawFrame>, BusError> {
        loop {
            match recv_frame(self.socket.as_raw_fd()) {
                Ok(Received::Frame(raw, drops, stamp)) => {
                    self.note_drop_counter(drops);
                    self.health.traffic_ok();
                    if raw.can_id & libc::CAN_ERR_FLAG != 0 {
                        self.stats.error_frames += 1;
                        let events = decode_error_frame(raw.can_id, &raw.data);
                        self.health.raise(events, &mut self.stats);
                        continue;
                    }
                    match classical_from_raw(&raw) {
                        Some(frame) => {
                            self.stats.frames_received += 1;
                            self.stats.bits_received += u64::from(crate::frame_bits(&frame));
                            self.last_stamp = stamp;
                            return Ok(Some(frame));
                        }
                        None => self.stats.rx_skipped_frames += 1,
                    }
                }
                Ok(Received::Malformed(drops)) => {
                    self.note_drop_counter(drops);
                    self.stats.rx_skipped_frames += 1;
                }
                Err(e) if is_would_block(&e) => return Ok(None),
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(self.os_error("receiving a frame", e)),
            }
        }
    }

    fn recv_deadline(&mut self, deadline: Instant) -> Result<Option<RawFrame>, BusError> {
        loop {
            if let Some(frame) = self.try_recv()? {
                return Ok(Some(frame));
            }
            if !self.wait_readable(deadline)? {
                return Ok(None);
            }
        }
    }

    fn stats(&self) -> BusStats {
        self.stats
    }

    fn take_events(&mut self) -> BusEvents {
        self.health.take()
    }

    fn condition(&self) -> BusCondition {
        self.health.condition()
    }

    fn last_arrival(&self) -> Option<Instant> {
        self.last_stamp.as_ref().and_then(arrival_of)
    }
}

/// Asks the kernel to stamp every frame received with the time it queued
/// it (`SO_TIMESTAMPNS`).
fn enable_arrival_stamps(fd: libc::c_int) -> io::Result<()> {
    enable_socket_flag(fd, libc::SO_TIMESTAMPNS)
}

/// Asks the kernel to attach the socket's drop counter to every frame
/// received (`SO_RXQ_OVFL`).
fn enable_drop_counter(fd: libc::c_int) -> io::Result<()> {
    enable_socket_flag(fd, SO_RXQ_OVFL)
}

/// Turns a boolean `SOL_SOCKET` option on.
fn enable_socket_flag(fd: libc::c_int, option: libc::c_int) -> io::Result<()> {
    let on: libc::c_int = 1;
    // SAFETY: setsockopt with a valid int option value.
    let r = unsafe {
        libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            option,
            (&on as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if r < 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn raw(can_id: u32, data: &[u8]) -> libc::can_frame {
        let mut f = socketcan::frame::can_frame_default();
        f.can_id = can_id;
        f.can_dlc = data.len() as u8;
        f.data[..data.len()].copy_from_slice(data);
        f
    }

    #[test]
    fn classical_frames_convert_others_are_refused() {
        let f = classical_from_raw(&raw(0x123, &[1, 2, 3])).unwrap();
        assert_eq!(f, RawFrame::new(0x123, &[1, 2, 3]).unwrap());
        assert_eq!(
            classical_from_raw(&raw(0x123 | libc::CAN_EFF_FLAG, &[1])),
            None
        );
        assert_eq!(
            classical_from_raw(&raw(0x123 | libc::CAN_RTR_FLAG, &[])),
            None
        );
        assert_eq!(
            classical_from_raw(&raw(libc::CAN_ERR_FLAG | 0x4, &[0; 8])),
            None
        );
        let mut long = raw(0x10, &[0; 8]);
        long.can_dlc = 12;
        assert_eq!(classical_from_raw(&long), None);
        // Stray bytes past the length never leak into the frame.
        let mut dirty = raw(0x10, &[9]);
        dirty.data[5] = 0xEE;
        assert_eq!(
            classical_from_raw(&dirty).unwrap().data,
            [9, 0, 0, 0, 0, 0, 0, 0]
        );
    }

    /// The `recvmsg` path and its drop counter, on a loopback UDP socket
    /// (the host kernel has no CAN; `SO_RXQ_OVFL` is a socket-level option
    /// that UDP honours the same way): datagrams of a CAN frame's size are
    /// read as frames, and the frames lost to a full queue are reported.
    #[test]
    fn recvmsg_reads_frames_and_the_drop_counter() {
        use std::net::UdpSocket;
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        rx.set_nonblocking(true).unwrap();
        let fd = rx.as_raw_fd();
        let small: libc::c_int = 1;
        // SAFETY: setsockopt with a valid int (the kernel rounds it up).
        unsafe {
            libc::setsockopt(
                fd,
                libc::SOL_SOCKET,
                libc::SO_RCVBUF,
                (&small as *const libc::c_int).cast(),
                std::mem::size_of::<libc::c_int>() as libc::socklen_t,
            );
        }
        enable_drop_counter(fd).unwrap();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut datagram = [0u8; 16];
        datagram[..4].copy_from_slice(&0x123u32.to_ne_bytes());
        datagram[4] = 3;
        datagram[8..11].copy_from_slice(&[7, 8, 9]);
        for _ in 0..2000 {
            tx.send_to(&datagram, rx.local_addr().unwrap()).unwrap();
        }
        // Reads every frame there is (waiting up to 5 s for the first);
        // returns how many and the last drop counter that came along.
        let drain = |at_least: u32| {
            let (mut frames, mut drops) = (0u32, None);
            let deadline = Instant::now() + std::time::Duration::from_secs(5);
            loop {
                match recv_frame(fd) {
                    Ok(Received::Frame(raw, d, _)) => {
                        frames += 1;
                        drops = d.or(drops);
                        let f = classical_from_raw(&raw).unwrap();
                        assert_eq!(f, RawFrame::new(0x123, &[7, 8, 9]).unwrap());
                    }
                    Ok(Received::Malformed(_)) => panic!("a 16-byte datagram is a frame"),
                    Err(e) if is_would_block(&e) => {
                        if frames >= at_least || Instant::now() > deadline {
                            return (frames, drops);
                        }
                    }
                    Err(e) => panic!("{e}"),
                }
            }
        };
        // The frames queued before the queue filled carry no counter (the
        // kernel attaches it only once something was dropped).
        let (queued, _) = drain(1);
        tx.send_to(&datagram, rx.local_addr().unwrap()).unwrap();
        let (after, drops) = drain(1);
        assert_eq!(after, 1);
        let drops = drops.expect("a frame after drops carries the drop count");
        assert_eq!(queued + drops, 2000, "{queued} queued, {drops} dropped");
        assert!(drops > 0);
        // A datagram of another size is malformed, not a frame.
        tx.send_to(&[1, 2, 3], rx.local_addr().unwrap()).unwrap();
        let deadline = Instant::now() + std::time::Duration::from_secs(5);
        loop {
            match recv_frame(fd) {
                Ok(Received::Malformed(_)) => break,
                Err(e) if is_would_block(&e) && Instant::now() < deadline => {}
                other => panic!("expected Malformed, got {}", other.is_ok()),
            }
        }
    }

    /// The arrival stamp, on a loopback UDP socket (`SO_TIMESTAMPNS` is a
    /// socket-level option UDP honours the same way): a frame read 30 ms
    /// after it was sent is stamped when it arrived, not when it was read.
    /// The kernel turns stamping at arrival on a moment after the first
    /// socket asks (deferred work); until then a frame is stamped when it is
    /// read, so the first tries may see that.
    #[test]
    fn a_frame_carries_its_arrival_not_its_read() {
        use std::net::UdpSocket;
        use std::time::Duration;
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        rx.set_nonblocking(true).unwrap();
        let fd = rx.as_raw_fd();
        enable_drop_counter(fd).unwrap();
        enable_arrival_stamps(fd).unwrap();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut datagram = [0u8; 16];
        datagram[..4].copy_from_slice(&0x011u32.to_ne_bytes());
        let mut stamped_at_arrival = false;
        for _ in 0..100 {
            let before_send = Instant::now();
            tx.send_to(&datagram, rx.local_addr().unwrap()).unwrap();
            std::thread::sleep(Duration::from_millis(30));
            let read_at = Instant::now();
            let arrival = loop {
                match recv_frame(fd) {
                    Ok(Received::Frame(_, _, stamp)) => break stamp.as_ref().and_then(arrival_of),
                    Err(e) if is_would_block(&e) => std::thread::sleep(Duration::from_millis(1)),
                    Err(e) => panic!("{e}"),
                    Ok(Received::Malformed(_)) => panic!("a 16-byte datagram is a frame"),
                }
            };
            let arrival = arrival.expect("SO_TIMESTAMPNS stamps the frame");
            // The realtime-to-monotonic conversion is good to far better
            // than a millisecond (the two clocks are read back to back).
            assert!(
                arrival + Duration::from_millis(1) >= before_send,
                "stamped {:?} before the send",
                before_send.saturating_duration_since(arrival)
            );
            if read_at.saturating_duration_since(arrival) >= Duration::from_millis(30) {
                stamped_at_arrival = true;
                break;
            }
        }
        assert!(
            stamped_at_arrival,
            "100 frames read 30 ms after their send were all stamped at the read"
        );
        // A stamp of now or of the future is now, never later.
        let mut now = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: a valid clock id and timespec.
        assert_eq!(
            unsafe { libc::clock_gettime(libc::CLOCK_REALTIME, &mut now) },
            0
        );
        now.tv_sec += 10;
        assert!(arrival_of(&now).unwrap() <= Instant::now());
    }

    #[test]
    fn os_errors_are_classified() {
        assert!(is_interface_down(&io::Error::from_raw_os_error(
            libc::ENETDOWN
        )));
        assert!(is_interface_down(&io::Error::from_raw_os_error(
            libc::ENXIO
        )));
        assert!(!is_interface_down(&io::Error::from_raw_os_error(
            libc::ENOBUFS
        )));
        let e = BusError::InterfaceDown {
            errno: libc::ENETDOWN,
        };
        assert!(e.to_string().contains("down"), "{e}");
        assert_eq!(e.events(), BusEvents::INTERFACE_DOWN);
        assert_eq!(BusError::TxOverrun.events(), BusEvents::TX_OVERRUN);
        assert_eq!(BusError::QueueFull.events(), BusEvents::NONE);
    }

    #[test]
    fn kernel_filter_keeps_id_mask_and_rejects_flags() {
        let k = kernel_filter(&IdFilter {
            id: 0x120,
            mask: 0x7F0,
        });
        let c: &libc::can_filter = k.as_ref();
        assert_eq!(c.can_id, 0x120);
        assert_eq!(c.can_mask, 0x7F0 | libc::CAN_EFF_FLAG | libc::CAN_RTR_FLAG);
        // The kernel's test, (rx & mask) == (id & mask), for an extended
        // frame with the same low bits:
        let ext = 0x120 | libc::CAN_EFF_FLAG;
        assert_ne!(ext & c.can_mask, c.can_id & c.can_mask);
    }

    #[test]
    fn filters_that_match_nothing_leave_the_kernel_list() {
        assert_eq!(kernel_filters(&[IdFilter::ACCEPT_NONE]).len(), 0);
        assert_eq!(kernel_filters(&[]).len(), 1);
        let two = kernel_filters(&[IdFilter::ACCEPT_NONE, IdFilter::exact(0x10)]);
        assert_eq!(two.len(), 1);
        let c: &libc::can_filter = two[0].as_ref();
        assert_eq!(c.can_id, 0x10);
    }

    #[test]
    fn bad_names_and_filter_counts_are_typed_errors() {
        for name in ["", "a-name-that-is-too-long", "can/0", "can 0", "nul\0"] {
            assert!(matches!(
                SocketCanBus::open(name, &[]),
                Err(BusError::InvalidInterfaceName { .. })
            ));
        }
        let many = vec![IdFilter::ACCEPT_ALL; MAX_SOCKET_FILTERS + 1];
        assert!(matches!(
            SocketCanBus::open("vcan0", &many),
            Err(BusError::TooManyFilters { .. })
        ));
    }

    #[test]
    fn the_bit_rate_query_becomes_the_medium() {
        assert_eq!(
            medium_of_query::<()>(Ok(Some(500_000))),
            BusMedium::SocketCan {
                bitrate_bps: Some(500_000)
            }
        );
        assert_eq!(
            medium_of_query::<()>(Ok(None)),
            BusMedium::SocketCan { bitrate_bps: None }
        );
        assert_eq!(medium_of_query(Err(())), BusMedium::SocketCanUnreadable);
    }

    #[test]
    fn open_errors_say_what_they_mean() {
        let e = open_error("can7", io::Error::from_raw_os_error(libc::ENODEV));
        assert!(matches!(e, BusError::InterfaceNotFound { ref ifname } if ifname == "can7"));
        assert!(e.to_string().contains("no such device"));
        let e = open_error("can7", io::Error::from_raw_os_error(libc::EAFNOSUPPORT));
        assert!(matches!(e, BusError::CanUnsupported { .. }));
        assert!(e.to_string().contains("no SocketCAN support"));
        // ENODEV from bind: the name exists, the device is not CAN.
        let e = bind_error("lo", io::Error::from_raw_os_error(libc::ENODEV));
        assert!(matches!(e, BusError::NotCanInterface { ref ifname, .. } if ifname == "lo"));
        assert!(e.to_string().contains("not a CAN interface"));
        assert!(!e.to_string().contains("type vcan &&"));
    }

    #[test]
    fn an_interface_that_is_not_can_is_named_so() {
        // The loopback interface exists on every Linux host with sysfs.
        let e = SocketCanBus::open("lo", &[]).unwrap_err();
        assert!(
            matches!(e, BusError::NotCanInterface { link_type: 772, .. }),
            "{e}"
        );
        assert!(check_is_can("no-such-if0").is_ok());
    }
}
