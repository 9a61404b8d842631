//! The NatNet client's sockets: the command channel (connect handshake, server description, model
//! definitions, keep-alive in unicast) and the data channel (multicast group or unicast port).
//! Frames are accepted on both sockets: servers differ in where unicast data goes.

use crate::config::NatNetConfig;
use crate::natnet::{self, message};
use socket2::{Domain, Protocol, Socket, Type};
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};
use std::time::Duration;
use thiserror::Error;
use tokio::net::UdpSocket;

/// A socket that could not be set up or used.
#[derive(Debug, Error)]
pub enum ClientError {
    /// Binding, joining or sending failed.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// Cause.
        source: std::io::Error,
    },
}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> ClientError {
    let what = what.into();
    move |source| ClientError::Io { what, source }
}

/// Which socket a datagram came in on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    /// The command socket.
    Command,
    /// The data socket.
    Data,
}

/// The two sockets of a NatNet client.
#[derive(Debug)]
pub struct NatNetClient {
    command: UdpSocket,
    data: UdpSocket,
    server: SocketAddr,
    multicast: bool,
}

fn reusable_udp(addr: SocketAddrV4) -> Result<std::net::UdpSocket, ClientError> {
    let s = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP))
        .map_err(io("create UDP socket"))?;
    s.set_reuse_address(true).map_err(io("SO_REUSEADDR"))?;
    // 120 Hz frames of a few kB each: a large receive buffer rides out scheduling hiccups.
    let _ = s.set_recv_buffer_size(4 << 20);
    s.set_nonblocking(true).map_err(io("non-blocking socket"))?;
    s.bind(&SocketAddr::V4(addr).into())
        .map_err(io(format!("bind {addr}")))?;
    Ok(s.into())
}

impl NatNetClient {
    /// Opens the sockets: the command socket on an ephemeral port of `local`, the data socket on
    /// `data_port` (joined to the multicast group when multicast).
    pub async fn open(cfg: &NatNetConfig) -> Result<Self, ClientError> {
        let command = UdpSocket::from_std(reusable_udp(SocketAddrV4::new(cfg.local, 0))?)
            .map_err(io("command socket"))?;
        let data_addr = if cfg.multicast {
            SocketAddrV4::new(Ipv4Addr::UNSPECIFIED, cfg.data_port)
        } else {
            SocketAddrV4::new(cfg.local, cfg.data_port)
        };
        let data = UdpSocket::from_std(reusable_udp(data_addr)?).map_err(io("data socket"))?;
        if cfg.multicast {
            data.join_multicast_v4(cfg.multicast_group, cfg.local)
                .map_err(io(format!("join multicast group {}", cfg.multicast_group)))?;
        }
        Ok(NatNetClient {
            command,
            data,
            server: SocketAddr::V4(SocketAddrV4::new(cfg.server, cfg.command_port)),
            multicast: cfg.multicast,
        })
    }

    /// The local address of the data socket.
    pub fn data_addr(&self) -> Result<SocketAddr, ClientError> {
        self.data.local_addr().map_err(io("data socket address"))
    }

    /// Whether keep-alives are needed (unicast).
    pub fn unicast(&self) -> bool {
        !self.multicast
    }

    /// Sends a request to the server's command port.
    pub async fn send(&self, id: u16, text: &str) -> Result<(), ClientError> {
        self.command
            .send_to(&natnet::encode_request(id, text), self.server)
            .await
            .map_err(io(format!("send to {}", self.server)))?;
        Ok(())
    }

    /// CONNECT.
    pub async fn connect(&self) -> Result<(), ClientError> {
        self.send(message::CONNECT, "push-mocap").await
    }

    /// REQUEST_MODELDEF.
    pub async fn request_model_def(&self) -> Result<(), ClientError> {
        self.send(message::REQUEST_MODELDEF, "").await
    }

    /// KEEPALIVE.
    pub async fn keep_alive(&self) -> Result<(), ClientError> {
        self.send(message::KEEPALIVE, "").await
    }

    /// The next datagram from either socket, into `buf`; returns its length and channel. `None`
    /// after `timeout` without one.
    pub async fn recv(
        &self,
        buf: &mut [u8],
        cmd_buf: &mut [u8],
        timeout: Duration,
    ) -> Result<Option<(usize, Channel)>, ClientError> {
        tokio::select! {
            r = self.data.recv_from(buf) => r.map(|(n, _)| Some((n, Channel::Data))).map_err(io("receive data")),
            r = self.command.recv_from(cmd_buf) => r.map(|(n, _)| Some((n, Channel::Command))).map_err(io("receive command reply")),
            _ = tokio::time::sleep(timeout) => Ok(None),
        }
    }
}
