//! The server's connections: HTTP/1 (hyper-util's server builder) with a header read timeout, at
//! most [`MAX_CONNECTIONS`] sockets at once, and a bounded graceful stop. `axum::serve` has
//! neither limit, so clients that never finish a request pile up for ever.

use axum::Router;
use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
use hyper_util::server::conn::auto::Builder;
use hyper_util::service::TowerToHyperService;
use std::collections::BTreeMap;
use std::future::Future;
use std::io::{self, IoSlice};
use std::net::SocketAddr;
use std::pin::{pin, Pin};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::task::{Context, Poll};
use std::time::{Duration, Instant};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpSocket, TcpStream};
use tokio::sync::{oneshot, watch, OwnedSemaphorePermit, Semaphore};
use tower::ServiceExt;

/// How long a client may take to send a request's head, and how long a kept-alive connection
/// may sit idle between requests.
pub const HEADER_TIMEOUT: Duration = Duration::from_secs(10);
/// Sockets open at once, WebSockets included: well under the descriptor limit, and enough for
/// the dashboard, scripts and a crowd of WebSocket viewers.
pub const MAX_CONNECTIONS: usize = 256;
/// How long a stop waits for the requests in flight.
const DRAIN_TIMEOUT: Duration = Duration::from_secs(3);
/// How long a new connection may take to deliver its request head before it can be closed to
/// make room: a client's head comes with its first packets, but a busy server may take a while
/// to read it.
const MIN_SILENT: Duration = Duration::from_millis(50);

/// A connection's slot, shared with [`Silent`] until the connection sends a request, so that
/// closing it to make room hands its slot to the newcomer at once.
type Slot = Arc<Mutex<Option<OwnedSemaphorePermit>>>;

/// Connections that have not sent a request yet, oldest first. At the cap the oldest of them is
/// closed to make room, so clients that never send a request cannot lock out one that does
/// (the e-stop); connections that have sent one wait their turn.
#[derive(Default)]
struct Silent {
    next_id: u64,
    waiting: BTreeMap<u64, Waiting>,
}

struct Waiting {
    since: Instant,
    slot: Slot,
    close: oneshot::Sender<()>,
}

/// What [`Silent::evict_oldest`] did.
enum Eviction {
    /// Closed the oldest: its slot.
    Closed(OwnedSemaphorePermit),
    /// The oldest is too young: try again then.
    NotBefore(Instant),
    /// Every connection has sent a request.
    NoneWaiting,
}

impl Silent {
    /// A new connection: its id, and what tells it to close.
    fn add(&mut self, slot: Slot) -> (u64, oneshot::Receiver<()>) {
        let id = self.next_id;
        self.next_id += 1;
        let (close, closed) = oneshot::channel();
        let since = Instant::now();
        self.waiting.insert(id, Waiting { since, slot, close });
        (id, closed)
    }

    /// The connection sent a request, or closed.
    fn remove(&mut self, id: u64) {
        self.waiting.remove(&id);
    }

    /// Closes every connection that has sent nothing: nothing of theirs is in flight.
    fn close_all(&mut self) {
        for (_, waiting) in std::mem::take(&mut self.waiting) {
            let _ = waiting.close.send(());
        }
    }

    /// Closes the oldest connection that has sent nothing for [`MIN_SILENT`].
    fn evict_oldest(&mut self, now: Instant) -> Eviction {
        while let Some(entry) = self.waiting.first_entry() {
            let evictable = entry.get().since + MIN_SILENT;
            if evictable > now {
                return Eviction::NotBefore(evictable);
            }
            let oldest = entry.remove();
            let slot = oldest
                .slot
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .take();
            // Closed already if its task is gone; its slot is taken all the same.
            let _ = oldest.close.send(());
            if let Some(slot) = slot {
                return Eviction::Closed(slot);
            }
        }
        Eviction::NoneWaiting
    }
}

fn lock(silent: &Mutex<Silent>) -> MutexGuard<'_, Silent> {
    silent.lock().unwrap_or_else(PoisonError::into_inner)
}

/// A socket with its slot: the slot frees when the socket closes, also after an upgrade to a
/// WebSocket has handed the socket on.
struct Counted {
    stream: TcpStream,
    _slot: Slot,
}

impl AsyncRead for Counted {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().stream).poll_read(cx, buf)
    }
}

impl AsyncWrite for Counted {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.get_mut().stream).poll_write(cx, buf)
    }

    fn poll_write_vectored(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.get_mut().stream).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.stream.is_write_vectored()
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().stream).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().stream).poll_shutdown(cx)
    }
}

/// Connections the kernel queues before they are accepted (Linux caps it at `somaxconn`): a
/// flood of connects then waits its turn with the e-stop's instead of dropping it for a 1 s
/// SYN retry.
const BACKLOG: u32 = 4096;

/// Listens on `addr` with a [`BACKLOG`]-deep queue.
pub fn bind(addr: SocketAddr) -> io::Result<TcpListener> {
    let socket = if addr.is_ipv4() {
        TcpSocket::new_v4()?
    } else {
        TcpSocket::new_v6()?
    };
    // As std's and tokio's listeners do: a restarted server can bind at once.
    #[cfg(unix)]
    socket.set_reuseaddr(true)?;
    socket.bind(addr)?;
    socket.listen(BACKLOG)
}

/// Errors of one connection, not of the listener: accept the next one at once.
fn is_connection_error(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::ConnectionRefused
            | io::ErrorKind::ConnectionAborted
            | io::ErrorKind::ConnectionReset
    )
}

/// Serves `router` on `listener` until `stop` completes, then gives the requests in flight
/// [`DRAIN_TIMEOUT`] to finish.
pub async fn serve(listener: TcpListener, router: Router, stop: impl Future<Output = ()>) {
    let mut builder = Builder::new(TokioExecutor::new());
    builder
        .http1()
        .timer(TokioTimer::new())
        .header_read_timeout(HEADER_TIMEOUT);
    let slots = Arc::new(Semaphore::new(MAX_CONNECTIONS));
    let silent = Arc::new(Mutex::new(Silent::default()));
    // Tells the connections to finish their requests and close.
    let (finish, finish_rx) = watch::channel(());
    // Each connection holds a receiver: the sender sees them all gone.
    let (open, open_rx) = watch::channel(());
    let mut stop = pin!(stop);
    loop {
        let stream = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((stream, _)) => stream,
                Err(e) if is_connection_error(&e) => continue,
                Err(_) => {
                    // Out of descriptors or memory: give the connections time to close.
                    tokio::time::sleep(Duration::from_secs(1)).await;
                    continue;
                }
            },
            () = &mut stop => break,
        };
        let slot = loop {
            if let Ok(slot) = Arc::clone(&slots).try_acquire_owned() {
                break Some(slot);
            }
            let now = Instant::now();
            let retry = match lock(&silent).evict_oldest(now) {
                Eviction::Closed(slot) => break Some(slot),
                Eviction::NotBefore(at) => Some(at),
                Eviction::NoneWaiting => None,
            };
            tokio::select! {
                slot = Arc::clone(&slots).acquire_owned() => break slot.ok(),
                () = tokio::time::sleep_until(retry.unwrap_or(now).into()), if retry.is_some() => {}
                () = &mut stop => break None,
            }
        };
        let Some(slot) = slot else { break };
        let slot = Arc::new(Mutex::new(Some(slot)));
        let (id, evicted) = lock(&silent).add(Arc::clone(&slot));
        let seen = Arc::clone(&silent);
        let service = router.clone().map_request(move |req| {
            lock(&seen).remove(id);
            req
        });
        let io = TokioIo::new(Counted {
            stream,
            _slot: slot,
        });
        let conn = builder
            .serve_connection_with_upgrades(io, TowerToHyperService::new(service))
            .into_owned();
        let closed = Arc::clone(&silent);
        let mut finish = finish_rx.clone();
        let open = open_rx.clone();
        tokio::spawn(async move {
            let mut conn = pin!(conn);
            let mut evicted = evicted;
            loop {
                tokio::select! {
                    // A failed connection is the client's business; the next one is served.
                    _ = conn.as_mut() => break,
                    Ok(()) = &mut evicted => break,
                    Ok(()) = finish.changed() => conn.as_mut().graceful_shutdown(),
                }
            }
            lock(&closed).remove(id);
            drop(open);
        });
    }
    drop(listener);
    lock(&silent).close_all();
    let _ = finish.send(());
    drop(open_rx);
    // A request whose body is still arriving would hold the stop until its 30 s timeout.
    let _ = tokio::time::timeout(DRAIN_TIMEOUT, open.closed()).await;
}
