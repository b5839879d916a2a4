//! A TCP proxy that delays, holds back and cuts: what the link to an operator's station meets
//! on a real network, made on one machine. The latency bench puts it between the robot's link
//! and the station's (its link variants, with 0 and 20 ms each way); the end-to-end tests cut
//! the link with it.

/// A TCP proxy between the two sides of a link: it adds a delay each way, now and then holds
/// a chunk back (as a lost segment's retransmission would, the later chunks waiting behind it:
/// TCP keeps order), and cuts the link — every connection closed, new ones closed at once —
/// until restored.
pub struct Proxy {
    /// Where it listens (127.0.0.1, a free port).
    pub addr: std::net::SocketAddr,
    state: std::sync::Arc<ProxyState>,
}

#[derive(Default)]
struct ProxyState {
    delay_ms: std::sync::atomic::AtomicU64,
    hold_every: std::sync::atomic::AtomicU64,
    hold_ms: std::sync::atomic::AtomicU64,
    cut: std::sync::atomic::AtomicBool,
    stop: std::sync::atomic::AtomicBool,
    conns: std::sync::Mutex<Vec<std::net::TcpStream>>,
}

impl Proxy {
    /// A proxy on 127.0.0.1 (a free port) to `target`, passing everything through at once
    /// until told otherwise.
    pub fn start(target: std::net::SocketAddr) -> std::io::Result<Proxy> {
        use std::sync::atomic::Ordering::Relaxed;
        let listener = std::net::TcpListener::bind("127.0.0.1:0")?;
        listener.set_nonblocking(true)?;
        let addr = listener.local_addr()?;
        let state = std::sync::Arc::new(ProxyState::default());
        let st = state.clone();
        std::thread::spawn(move || {
            while !st.stop.load(Relaxed) {
                match listener.accept() {
                    Ok((client, _)) => {
                        if st.cut.load(Relaxed) {
                            continue; // dropped: closed at once
                        }
                        // A connection that cannot be made or shared is dropped: its peer
                        // sees a closed link, as with a real one.
                        let _ = join(client, target, &st);
                    }
                    Err(_) => std::thread::sleep(std::time::Duration::from_millis(2)),
                }
            }
        });
        Ok(Proxy { addr, state })
    }

    /// Delays every chunk by `ms` each way.
    pub fn set_delay_ms(&self, ms: u64) {
        self.state
            .delay_ms
            .store(ms, std::sync::atomic::Ordering::Relaxed);
    }

    /// Holds back every `every`-th chunk (each way) by `ms` more; 0 for none.
    pub fn hold_now_and_then(&self, every: u64, ms: u64) {
        use std::sync::atomic::Ordering::Relaxed;
        self.state.hold_ms.store(ms, Relaxed);
        self.state.hold_every.store(every, Relaxed);
    }

    /// Cuts the link: every connection closed, new ones refused until [`Proxy::restore`].
    pub fn cut(&self) {
        self.state
            .cut
            .store(true, std::sync::atomic::Ordering::Relaxed);
        let mut conns = self.state.conns.lock().unwrap_or_else(|e| e.into_inner());
        for c in conns.drain(..) {
            let _ = c.shutdown(std::net::Shutdown::Both);
        }
    }

    /// Lets connections through again.
    pub fn restore(&self) {
        self.state
            .cut
            .store(false, std::sync::atomic::Ordering::Relaxed);
    }
}

impl Drop for Proxy {
    fn drop(&mut self) {
        self.state
            .stop
            .store(true, std::sync::atomic::Ordering::Relaxed);
        self.cut();
    }
}

/// Joins an accepted `client` to a new connection to `target`, both ways.
fn join(
    client: std::net::TcpStream,
    target: std::net::SocketAddr,
    st: &std::sync::Arc<ProxyState>,
) -> std::io::Result<()> {
    let server = std::net::TcpStream::connect(target)?;
    client.set_nonblocking(false)?;
    client.set_nodelay(true)?;
    server.set_nodelay(true)?;
    let (c2, s2, c3, s3) = (
        client.try_clone()?,
        server.try_clone()?,
        client.try_clone()?,
        server.try_clone()?,
    );
    st.conns
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .extend([c2, s2]);
    pump(c3, s3, st.clone());
    pump(server, client, st.clone());
    Ok(())
}

/// One direction of a proxied connection: a reader stamping each chunk with when it may go on,
/// a writer sending them in order no earlier than that.
fn pump(
    mut from: std::net::TcpStream,
    mut to: std::net::TcpStream,
    st: std::sync::Arc<ProxyState>,
) {
    use std::io::{Read, Write};
    use std::sync::atomic::Ordering::Relaxed;
    let (tx, rx) = std::sync::mpsc::channel::<(std::time::Instant, Vec<u8>)>();
    std::thread::spawn(move || {
        let mut buf = vec![0u8; 65536];
        let mut chunks = 0u64;
        loop {
            match from.read(&mut buf) {
                Ok(0) | Err(_) => break,
                Ok(n) => {
                    chunks += 1;
                    let mut delay = st.delay_ms.load(Relaxed);
                    let every = st.hold_every.load(Relaxed);
                    if every > 0 && chunks % every == 0 {
                        delay += st.hold_ms.load(Relaxed);
                    }
                    let at = std::time::Instant::now() + std::time::Duration::from_millis(delay);
                    if tx.send((at, buf[..n].to_vec())).is_err() {
                        break;
                    }
                }
            }
        }
    });
    std::thread::spawn(move || {
        for (at, bytes) in rx {
            let now = std::time::Instant::now();
            if at > now {
                std::thread::sleep(at - now);
            }
            if to.write_all(&bytes).is_err() {
                break;
            }
        }
        let _ = to.shutdown(std::net::Shutdown::Write);
    });
}
