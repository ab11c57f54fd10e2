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
use std::pin::{pin, Pin};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::task::{Context, Poll};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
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

/// Connections that have not sent a request yet, oldest first. At the cap the oldest of them is
/// closed to make room, so clients that never send a request cannot lock out one that does
/// (the e-stop); connections that have sent one wait their turn.
#[derive(Default)]
struct Silent {
    next_id: u64,
    waiting: BTreeMap<u64, oneshot::Sender<()>>,
}

impl Silent {
    /// A new connection: its id, and what tells it to close.
    fn add(&mut self) -> (u64, oneshot::Receiver<()>) {
        let id = self.next_id;
        self.next_id += 1;
        let (tx, rx) = oneshot::channel();
        self.waiting.insert(id, tx);
        (id, rx)
    }

    /// The connection sent a request, or closed.
    fn remove(&mut self, id: u64) {
        self.waiting.remove(&id);
    }

    /// Closes the oldest connection that has sent nothing; `false` if there is none.
    fn evict_oldest(&mut self) -> bool {
        while let Some((_, tx)) = self.waiting.pop_first() {
            if tx.send(()).is_ok() {
                return true;
            }
        }
        false
    }
}

fn lock(silent: &Mutex<Silent>) -> MutexGuard<'_, Silent> {
    silent.lock().unwrap_or_else(PoisonError::into_inner)
}

/// A socket with its slot: the slot frees when the socket closes, also after an upgrade to a
/// WebSocket has handed the socket on.
struct Counted {
    stream: TcpStream,
    _slot: OwnedSemaphorePermit,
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
        let slot = match Arc::clone(&slots).try_acquire_owned() {
            Ok(slot) => slot,
            Err(_) => {
                lock(&silent).evict_oldest();
                tokio::select! {
                    slot = Arc::clone(&slots).acquire_owned() => match slot {
                        Ok(slot) => slot,
                        Err(_) => break,
                    },
                    () = &mut stop => break,
                }
            }
        };
        let (id, evicted) = lock(&silent).add();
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
    let _ = finish.send(());
    drop(open_rx);
    // Connections still waiting for a request head would hold the stop until their timeout.
    let _ = tokio::time::timeout(DRAIN_TIMEOUT, open.closed()).await;
}
