//! botlab's control server and tools as a library: the `botlab` binary is its command line, and
//! the fuzz targets reach the server's parsers (robot.toml, the API's bodies, the WebSocket's
//! messages, the RPLidar's bytes) through it.

pub mod api;
pub mod cli;
pub mod config;
pub mod files;
pub mod hw;
pub mod plot;
pub mod runtime;
pub mod serve;
pub mod sim_link;
