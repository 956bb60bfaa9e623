//! The `[operator]` section: dynreg-operator, the operator's page in a browser
//! (docs/operator.md).
//!
//! Every key has a default, so `[operator]` may be empty or absent: the page is on, on this
//! host only. A page that can disarm the cell must not be reachable from the network by
//! accident, so an address that is not loopback is refused unless `allow_remote` says so.

use std::net::SocketAddr;

use serde::Deserialize;

use crate::Check;

/// The `[operator]` section.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OperatorConfig {
    /// Run dynreg-operator as a process of `dynreg up`.
    pub enabled: bool,
    /// The address and port to serve the page on (`127.0.0.1:8480`; port 0: any free one,
    /// which the process logs and puts in its heartbeat's detail).
    pub bind: String,
    /// Allow a `bind` address that is not loopback (anyone who reaches it can hold and
    /// disarm the cell). Off: such an address is refused.
    pub allow_remote: bool,
}

impl Default for OperatorConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            bind: "127.0.0.1:8480".into(),
            allow_remote: false,
        }
    }
}

impl OperatorConfig {
    /// The address to serve on (validated at load).
    pub fn bind_addr(&self) -> SocketAddr {
        self.bind
            .parse()
            .unwrap_or(SocketAddr::from(([127, 0, 0, 1], 8480)))
    }

    pub(crate) fn validate(&self, check: &mut Check) {
        match self.bind.parse::<SocketAddr>() {
            Err(_) => check.fail(
                "operator.bind",
                format!(
                    "expected an IP address and port (e.g. \"127.0.0.1:8480\"), found {:?}",
                    self.bind
                ),
            ),
            Ok(addr) => check.require(
                "operator.bind",
                addr.ip().is_loopback() || self.allow_remote,
                format!(
                    "{addr} is not a loopback address: the page can hold and disarm the cell; \
                     set operator.allow_remote = true to serve it beyond this host"
                ),
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;

    fn parse(text: &str) -> Result<OperatorConfig, String> {
        let c: OperatorConfig = toml::from_str(text).map_err(|e| e.to_string())?;
        let mut check = Check::new(Path::new("test.toml"));
        c.validate(&mut check);
        check.finish().map_err(|e| e.to_string())?;
        Ok(c)
    }

    #[test]
    fn an_empty_section_is_the_defaults_on_and_loopback() {
        let c = parse("").unwrap();
        assert_eq!(c, OperatorConfig::default());
        assert!(c.enabled && !c.allow_remote);
        assert_eq!(c.bind_addr(), SocketAddr::from(([127, 0, 0, 1], 8480)));
    }

    #[test]
    fn a_remote_address_is_one_error_unless_allowed() {
        let e = parse("bind = \"0.0.0.0:8480\"").unwrap_err();
        assert!(
            e.contains("operator.bind") && e.contains("not a loopback address"),
            "{e}"
        );
        assert_eq!(e.matches("operator.bind").count(), 1, "{e}");
        let c = parse("bind = \"0.0.0.0:8480\"\nallow_remote = true").unwrap();
        assert_eq!(c.bind_addr(), SocketAddr::from(([0, 0, 0, 0], 8480)));
        assert!(parse("bind = \"[::1]:0\"").is_ok());
    }

    #[test]
    fn bad_values_name_their_key() {
        let e = parse("bind = \"localhost:8480\"").unwrap_err();
        assert!(
            e.contains("operator.bind") && e.contains("IP address"),
            "{e}"
        );
        assert!(parse("bind = \"127.0.0.1\"").unwrap_err().contains("port"));
        assert!(parse("port = 3").unwrap_err().contains("unknown field"));
    }
}
