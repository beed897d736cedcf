//! `--live`: the Foxglove live view a command starts before it records and closes after.

use crate::cli::LiveArgs;
use anyhow::Result;
use scensory_dataset::recording::Mirror;
use scensory_live::LiveServer;

/// The live view `args` asks for, started and announced on stderr; `None` without `--live`.
pub(super) fn start(args: &LiveArgs) -> Result<Option<LiveServer>> {
    let Some(addr) = args.live else {
        return Ok(None);
    };
    let server = LiveServer::start(addr)?;
    tell!(
        "live: {} (Foxglove: Open connection > Foxglove WebSocket; panels: examples/foxglove-layout.json)",
        server.url()
    );
    Ok(Some(server))
}

/// The mirror the recorders get: the server's, or none.
pub(super) fn mirror(server: Option<&LiveServer>) -> Mirror {
    server.map_or_else(Mirror::none, LiveServer::mirror)
}

/// Closes the view after sending what is queued, and says what it streamed and dropped.
pub(super) fn stop(server: Option<LiveServer>) {
    if let Some(server) = server {
        let s = server.stop();
        tell!(
            "live: {} messages streamed, {} dropped from the view (the files have every message)",
            s.forwarded,
            s.dropped
        );
    }
}
