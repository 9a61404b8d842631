//! A NatNet server that speaks the protocol like Motive does, for tests, the benchmark and trying
//! the stack without a mocap system: it answers CONNECT with its description, REQUEST_MODELDEF with
//! the model definitions, counts keep-alives, and sends frames to every connected client's data
//! port (unicast) in the layout of its version.

use push_mocap::natnet::{
    self, message, ConnectionInfo, FrameOfData, ModelDef, ServerInfo, Version,
};
use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use tokio::net::UdpSocket;

/// What the server has seen.
#[derive(Debug, Default)]
pub struct ServerCounters {
    /// CONNECT requests.
    pub connects: AtomicU64,
    /// REQUEST_MODELDEF requests.
    pub model_requests: AtomicU64,
    /// KEEPALIVE messages.
    pub keepalives: AtomicU64,
    /// Frames sent (per client).
    pub frames_sent: AtomicU64,
}

/// The server.
#[derive(Debug, Clone)]
pub struct TestServer {
    socket: Arc<UdpSocket>,
    app_name: Arc<str>,
    clock_hz: u64,
    version: Version,
    model: Arc<ModelDef>,
    client_data_port: u16,
    clients: Arc<Mutex<Vec<IpAddr>>>,
    /// Counters.
    pub counters: Arc<ServerCounters>,
}

impl TestServer {
    /// Binds the command socket on `addr` (port 0 for any) and starts answering requests; unicast
    /// frames go to each client's address at `client_data_port`.
    pub async fn start(
        addr: SocketAddr,
        version: Version,
        model: ModelDef,
        client_data_port: u16,
    ) -> std::io::Result<TestServer> {
        Self::start_as(
            "push-mocap test server",
            addr,
            version,
            model,
            client_data_port,
            10_000_000,
        )
        .await
    }

    /// [`TestServer::start`] with the application name and the high-resolution clock's rate
    /// (ticks per second) its description announces.
    pub async fn start_as(
        app_name: &str,
        addr: SocketAddr,
        version: Version,
        model: ModelDef,
        client_data_port: u16,
        clock_hz: u64,
    ) -> std::io::Result<TestServer> {
        let socket = Arc::new(UdpSocket::bind(addr).await?);
        let server = TestServer {
            socket,
            app_name: app_name.into(),
            clock_hz,
            version,
            model: Arc::new(model),
            client_data_port,
            clients: Arc::default(),
            counters: Arc::default(),
        };
        let s = server.clone();
        tokio::spawn(async move { s.serve().await });
        Ok(server)
    }

    /// The command address clients connect to.
    pub fn command_addr(&self) -> std::io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// Clients connected so far.
    pub fn clients(&self) -> usize {
        self.clients.lock().map_or(0, |c| c.len())
    }

    fn info(&self) -> ServerInfo {
        ServerInfo {
            app_name: self.app_name.to_string(),
            app_version: [3, 1, 0, 0],
            natnet_version: [self.version.major, self.version.minor, 0, 0],
            connection: Some(ConnectionInfo {
                clock_hz: self.clock_hz,
                data_port: self.client_data_port,
                multicast: false,
                multicast_group: natnet::MULTICAST_GROUP,
            }),
        }
    }

    async fn serve(&self) {
        let mut buf = vec![0u8; natnet::MAX_PACKET];
        while let Ok((n, from)) = self.socket.recv_from(&mut buf).await {
            let Ok((id, _)) = natnet::split_packet(&buf[..n]) else {
                continue;
            };
            let reply = match id {
                message::CONNECT => {
                    self.counters.connects.fetch_add(1, Ordering::Relaxed);
                    if let Ok(mut c) = self.clients.lock() {
                        if !c.contains(&from.ip()) {
                            c.push(from.ip());
                        }
                    }
                    Some(natnet::encode_server_info(&self.info()))
                }
                message::REQUEST_MODELDEF => {
                    self.counters.model_requests.fetch_add(1, Ordering::Relaxed);
                    Some(natnet::encode_model_def(&self.model, self.version))
                }
                message::KEEPALIVE => {
                    self.counters.keepalives.fetch_add(1, Ordering::Relaxed);
                    None
                }
                _ => Some(natnet::encode_request(message::UNRECOGNIZED_REQUEST, "")),
            };
            if let Some(r) = reply {
                let _ = self.socket.send_to(&r, from).await;
            }
        }
    }

    /// Sends one frame to every connected client; returns how many got it.
    pub async fn send_frame(&self, f: &FrameOfData) -> usize {
        let bytes = natnet::encode_frame(f, self.version);
        let clients: Vec<IpAddr> = self.clients.lock().map(|c| c.clone()).unwrap_or_default();
        let mut sent = 0;
        for ip in clients {
            if self
                .socket
                .send_to(&bytes, SocketAddr::new(ip, self.client_data_port))
                .await
                .is_ok()
            {
                sent += 1;
                self.counters.frames_sent.fetch_add(1, Ordering::Relaxed);
            }
        }
        sent
    }
}
