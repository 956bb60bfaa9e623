//! The `[foxglove]` section: dynreg-foxglove, the live view for the Foxglove app over the
//! Foxglove SDK's WebSocket server (docs/foxglove.md).
//!
//! Every key has a default, so `[foxglove]` may be empty; an absent section is the
//! defaults, which are off: the view costs a process and a port, and only an operator
//! who looks needs it.

use std::net::IpAddr;

use serde::Deserialize;

use crate::Check;

/// The `[foxglove]` section.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FoxgloveConfig {
    /// Run dynreg-foxglove as a stage of `dynreg up`.
    pub enabled: bool,
    /// The address to listen on, an IP address (`127.0.0.1`: this host only; `0.0.0.0`
    /// every interface: anyone on the network sees the cell).
    pub bind: String,
    /// The TCP port, 1..=65535 (Foxglove's usual 8765).
    pub port: u16,
}

impl Default for FoxgloveConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            bind: "127.0.0.1".into(),
            port: 8765,
        }
    }
}

impl FoxgloveConfig {
    /// The bind address (validated at load).
    pub fn bind_ip(&self) -> IpAddr {
        self.bind.parse().unwrap_or(IpAddr::from([127, 0, 0, 1]))
    }

    pub(crate) fn validate(&self, check: &mut Check) {
        check.require(
            "foxglove.bind",
            self.bind.parse::<IpAddr>().is_ok(),
            format!(
                "expected an IP address (e.g. \"127.0.0.1\"), found {:?}",
                self.bind
            ),
        );
        check.int_range("foxglove.port", i64::from(self.port), 1, 65_535);
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;

    fn parse(text: &str) -> Result<FoxgloveConfig, String> {
        let c: FoxgloveConfig = toml::from_str(text).map_err(|e| e.to_string())?;
        let mut check = Check::new(Path::new("test.toml"));
        c.validate(&mut check);
        check.finish().map_err(|e| e.to_string())?;
        Ok(c)
    }

    #[test]
    fn an_empty_section_is_the_defaults_off_and_loopback() {
        let c = parse("").unwrap();
        assert_eq!(c, FoxgloveConfig::default());
        assert!(!c.enabled);
        assert_eq!((c.port, c.bind_ip()), (8765, IpAddr::from([127, 0, 0, 1])));
    }

    #[test]
    fn every_key_parses_and_bad_values_name_their_key() {
        let c = parse("enabled = true\nbind = \"0.0.0.0\"\nport = 8766\n").unwrap();
        assert!(c.enabled);
        assert_eq!((c.port, c.bind_ip()), (8766, IpAddr::from([0, 0, 0, 0])));
        let e = parse("bind = \"localhost\"").unwrap_err();
        assert!(
            e.contains("foxglove.bind") && e.contains("IP address"),
            "{e}"
        );
        let e = parse("port = 0").unwrap_err();
        assert!(e.contains("foxglove.port"), "{e}");
        assert!(parse("rate_hz = 3").unwrap_err().contains("unknown field"));
    }
}
