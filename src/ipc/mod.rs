//! The shared-memory edge: iceoryx2 services, the real-time daemon around the controller,
//! the simulated robot driver and Mocap as separate processes, the session log, and the
//! launcher that starts a rig's processes together (and the demo built on it).

pub mod daemon;
pub mod demo;
pub mod launch;
pub mod messages;
pub mod session;
pub mod sim;

use std::fmt::Debug;
use std::path::{Path, PathBuf};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSetRunError, WaitSetRunResult};

/// What went wrong at the IPC edge, naming the node, service or file at fault.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IpcError {
    /// iceoryx2 refused what was asked (`what`: the node, service, port or WaitSet).
    #[error("{what}: {detail}")]
    Iceoryx { what: String, detail: String },
    /// The set-point service admits one publisher.
    #[error("{detail}\n(refusing to start: another daemon already drives {service})")]
    SecondDaemon { service: String, detail: String },
    /// An output file (summary, truth CSV, plot) could not be written.
    #[error(transparent)]
    Output(#[from] crate::io::OutputError),
    /// A file a process was to leave (a peer's summary) could not be read.
    #[error("{}: {what}", path.display())]
    Input { path: PathBuf, what: String },
    #[error(transparent)]
    Session(#[from] session::SessionError),
    #[error(transparent)]
    Launch(#[from] launch::LaunchError),
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
}

pub type IpcResult<T> = Result<T, IpcError>;

/// Maps an iceoryx2 error (they are `Debug`) to an [`IpcError`] saying what was asked.
fn iox<E: Debug>(what: impl Into<String>) -> impl FnOnce(E) -> IpcError {
    let what = what.into();
    move |e| IpcError::Iceoryx {
        what,
        detail: format!("{e:?}"),
    }
}

/// Writes a summary or report file through the temporary-file-and-rename path.
pub(crate) fn write_output(path: &Path, bytes: &[u8]) -> IpcResult<()> {
    Ok(crate::io::write_output(path, bytes)?)
}

/// A value as pretty JSON, written to `path`.
pub(crate) fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> IpcResult<()> {
    let json =
        serde_json::to_string_pretty(value).map_err(|e| crate::io::OutputError::new(path, e))?;
    write_output(path, json.as_bytes())
}

/// Removes what dead processes left in shared memory (a killed peer's ports), so that a
/// restarted peer can take their place.
pub fn clean_dead_nodes() {
    let Ok(config) = ipc_config() else {
        return;
    };
    let _ = Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            let _ = view.try_remove_stale_resources();
        }
        CallbackProgression::Continue
    });
}

/// The environment variable naming robcap's iceoryx2 root folder.
pub const ROOT_ENV: &str = "ROBCAP_IPC_ROOT";

/// robcap's iceoryx2 configuration, the same in every robcap process: built here (never
/// read from an iceoryx2 config file in the working directory, which would let the folder a
/// process starts in move its shared memory), with its root folder from `ROBCAP_IPC_ROOT`
/// when set — on the rig a folder only the daemon's user can write, such as the systemd
/// unit's `/run/robcap/iceoryx2/`, so that no other user can take a service (audit H6) —
/// and iceoryx2's default `/tmp/iceoryx2/` otherwise. See docs/ipc.md.
pub fn ipc_config() -> IpcResult<&'static Config> {
    static CONFIG: std::sync::OnceLock<Result<Config, String>> = std::sync::OnceLock::new();
    CONFIG
        .get_or_init(|| {
            let mut c = Config::default();
            if let Ok(root) = std::env::var(ROOT_ENV) {
                let root = if root.ends_with('/') {
                    root
                } else {
                    format!("{root}/")
                };
                let path = iceoryx2::prelude::Path::new(root.as_bytes())
                    .map_err(|e| format!("{ROOT_ENV}={root}: not a usable folder ({e:?})"))?;
                c.global.set_root_path(&path);
            }
            Ok(c)
        })
        .as_ref()
        .map_err(|what| IpcError::Iceoryx {
            what: "iceoryx2 configuration".into(),
            detail: what.clone(),
        })
}

/// The iceoryx2 root folder in use.
pub fn ipc_root() -> PathBuf {
    ipc_config().map_or_else(
        |_| PathBuf::from("/tmp/iceoryx2"),
        |c| PathBuf::from(c.global.root_path().to_string()),
    )
}

/// Why a node may fail: a root folder this user cannot write (another user's processes
/// created it).
fn permission_hint() -> String {
    let root = ipc_root();
    let Ok(c) = std::ffi::CString::new(root.as_os_str().as_encoded_bytes()) else {
        return String::new();
    };
    // SAFETY: access(2) on a NUL-terminated path.
    let writable = unsafe { libc::access(c.as_ptr(), libc::W_OK) } == 0;
    if root.exists() && !writable {
        format!(
            " — this user cannot write the iceoryx2 root {} (another user's processes own it); run as that user, or give this rig its own folder with {ROOT_ENV} (docs/ipc.md)",
            root.display()
        )
    } else {
        String::new()
    }
}

pub fn node(name: &str) -> IpcResult<Node<ipc::Service>> {
    let n: NodeName = name
        .try_into()
        .map_err(iox(format!("node name {name:?}")))?;
    NodeBuilder::new()
        .name(&n)
        .config(ipc_config()?)
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<ipc::Service>()
        .map_err(|e| IpcError::Iceoryx {
            what: format!("cannot create the iceoryx2 node {name}"),
            detail: format!("{e:?}{}", permission_hint()),
        })
}

/// Opens (or creates) a publish–subscribe service with the settings every robcap process
/// uses for it, so that any start order works. `max_publishers` = 1 makes a second
/// publisher (a second daemon) fail.
fn service<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
    max_publishers: usize,
) -> IpcResult<iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>>
{
    let sn: ServiceName = name
        .try_into()
        .map_err(iox(format!("service name {name:?}")))?;
    node.service_builder(&sn)
        .publish_subscribe::<T>()
        .max_publishers(max_publishers)
        .max_subscribers(8)
        .history_size(0)
        .subscriber_max_buffer_size(16)
        .open_or_create()
        .map_err(iox(format!("service {name} (a peer built with another message schema, or with other service settings?)")))
}

pub fn publisher<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
    max_publishers: usize,
) -> IpcResult<Publisher<ipc::Service, T, ()>> {
    service::<T>(node, name, max_publishers)?
        .publisher_builder()
        .create()
        .map_err(iox(format!("service {name}: cannot publish (another process already publishes here — is a second instance running?)")))
}

pub fn subscriber<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
    max_publishers: usize,
) -> IpcResult<Subscriber<ipc::Service, T, ()>> {
    service::<T>(node, name, max_publishers)?
        .subscriber_builder()
        .create()
        .map_err(iox(format!("service {name}: cannot subscribe")))
}

/// The latest of everything waiting on a subscriber (older samples are dropped: a control
/// loop wants the newest state).
pub fn latest<T: Debug + ZeroCopySend + Copy + 'static>(
    sub: &Subscriber<ipc::Service, T, ()>,
) -> Option<T> {
    let mut last = None;
    while let Ok(Some(s)) = sub.receive() {
        last = Some(*s);
    }
    last
}

/// Runs a WaitSet until a termination request (SIGINT, SIGTERM) or the callback stops it.
/// An interrupted wait (SIGCONT after a SIGSTOP, any other signal) is not a request to stop:
/// the loop goes on (audit H2). SIGHUP is ignored, so closing a terminal does not kill the
/// process without bringing the arm to rest.
pub fn run_waitset(
    waitset: &WaitSet<ipc::Service>,
    mut callback: impl FnMut(WaitSetAttachmentId<ipc::Service>) -> CallbackProgression,
) -> Result<WaitSetRunResult, WaitSetRunError> {
    ignore_hangup();
    loop {
        match waitset.wait_and_process(&mut callback) {
            Ok(WaitSetRunResult::Interrupt) => continue,
            other => return other,
        }
    }
}

/// SIGHUP (a closed terminal, a killed launcher) must not end a process that drives an arm.
pub fn ignore_hangup() {
    // SAFETY: setting a signal's disposition to SIG_IGN.
    unsafe {
        libc::signal(libc::SIGHUP, libc::SIG_IGN);
    }
}

/// Sends an operator command (enable or disable) to the daemon on `prefix`'s services.
pub fn send_command(prefix: &str, enable: bool) -> IpcResult<String> {
    use messages::*;
    let names = ServiceNames::new(prefix);
    let node = node("robcap-command")?;
    let p = publisher::<Command>(&node, &names.command, 4)?;
    // A sequence from the clock: later commands always compare greater.
    p.send_copy(Command {
        schema: SCHEMA_VERSION,
        command: if enable {
            COMMAND_ENABLE
        } else {
            COMMAND_DISABLE
        },
        sequence: monotonic_ns(),
    })
    .map_err(iox(format!("{}: send", names.command)))?;
    // give the subscriber a moment to connect before the publisher goes away
    std::thread::sleep(std::time::Duration::from_millis(50));
    Ok(names.command)
}
