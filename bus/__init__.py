"""The bus: Zenoh sessions from config, the topic catalog, messages and codecs, the service base,
clocks, frames and the MCAP recorder. Knows no component."""
