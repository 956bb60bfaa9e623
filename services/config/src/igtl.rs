//! The `[igtl]` section: dynreg-igtl, the OpenIGTLink server for 3D Slicer (docs/slicer.md).
//!
//! Every key has a default, so `[igtl]` may be empty; an absent section is the defaults
//! with `enabled = false` (the shipped configuration turns it on).

use std::net::IpAddr;

use serde::Deserialize;

use crate::Check;

/// The `[igtl.devices]` table: the OpenIGTLink device names (1 to 20 printable ASCII
/// characters each, all different).
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IgtlDevices {
    /// TRANSFORM of the implant target `T_D0_implant`.
    pub target: String,
    /// TRANSFORM of the commanded drill tip `T_D0_D6 · T_D6_tool`.
    pub commanded: String,
    /// TRANSFORM of the actual drill tip `T_D0_D6_actual · T_D6_tool`.
    pub actual: String,
    /// STATUS of the gate.
    pub status: String,
    /// The TRANSFORM a client sends to move the plan (`T_M6_implant`).
    pub plan: String,
}

impl Default for IgtlDevices {
    fn default() -> Self {
        Self {
            target: "ImplantTarget".into(),
            commanded: "DrillCommanded".into(),
            actual: "DrillActual".into(),
            status: "GateStatus".into(),
            plan: "ImplantPlan".into(),
        }
    }
}

impl IgtlDevices {
    /// The names with their keys, in order.
    pub fn named(&self) -> [(&'static str, &str); 5] {
        [
            ("target", &self.target),
            ("commanded", &self.commanded),
            ("actual", &self.actual),
            ("status", &self.status),
            ("plan", &self.plan),
        ]
    }
}

/// The `[igtl]` section.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IgtlConfig {
    /// Run dynreg-igtl as a stage of `dynreg up`.
    pub enabled: bool,
    /// The address to listen on, an IP address (`127.0.0.1`: this host only; `0.0.0.0`
    /// every interface, which lets anyone on the network see the cell and ask for plan
    /// updates).
    pub bind: String,
    /// The TCP port, 1..=65535 (OpenIGTLink's usual 18944).
    pub port: u16,
    /// Messages per second per stream, 1..=500.
    pub rate_hz: f64,
    /// Whether a plan TRANSFORM from a client is forwarded to registration as a
    /// plan-update (registration still refuses it while the gate tracks).
    pub plan_updates: bool,
    /// Clients at once, 1..=64.
    pub max_clients: u32,
    /// Queued bytes per client before its oldest frames are dropped, KiB, 4..=65536.
    pub client_queue_kib: u32,
    /// A client whose queue has not moved for this long is disconnected, ms, 100..=60000.
    pub client_stall_ms: u32,
    /// Device names.
    pub devices: IgtlDevices,
    /// Whether a plan from the network may become a **proposal** at all. Off (the default):
    /// registration refuses every plan-update, logging the sender. On: a plan is kept as a
    /// proposal that is never a target until an operator accepts it at the console
    /// (`dynreg plan show`, `dynreg plan accept ID`); OpenIGTLink has no authentication.
    pub accept_plans: bool,
    /// The largest move of the implant's position a proposal may ask for, mm (0.1..=50):
    /// farther is refused when it arrives.
    pub max_plan_change_mm: f64,
    /// The largest turn of the implant's orientation a proposal may ask for, degrees
    /// (0.1..=45).
    pub max_plan_change_deg: f64,
}

impl Default for IgtlConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            bind: "127.0.0.1".into(),
            port: 18944,
            rate_hz: 60.0,
            plan_updates: true,
            max_clients: 8,
            client_queue_kib: 256,
            client_stall_ms: 2000,
            devices: IgtlDevices::default(),
            accept_plans: false,
            max_plan_change_mm: 5.0,
            max_plan_change_deg: 5.0,
        }
    }
}

impl IgtlConfig {
    /// The bind address (validated at load).
    pub fn bind_ip(&self) -> IpAddr {
        self.bind.parse().unwrap_or(IpAddr::from([127, 0, 0, 1]))
    }

    /// The streams' period, ns.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz.max(1.0)) as u64
    }

    pub(crate) fn validate(&self, check: &mut Check) {
        check.require(
            "igtl.bind",
            self.bind.parse::<IpAddr>().is_ok(),
            format!(
                "expected an IP address (e.g. \"127.0.0.1\"), found {:?}",
                self.bind
            ),
        );
        check.int_range("igtl.port", i64::from(self.port), 1, 65_535);
        check.range("igtl.rate_hz", self.rate_hz, 1.0, 500.0);
        check.int_range("igtl.max_clients", i64::from(self.max_clients), 1, 64);
        check.int_range(
            "igtl.client_queue_kib",
            i64::from(self.client_queue_kib),
            4,
            65_536,
        );
        check.int_range(
            "igtl.client_stall_ms",
            i64::from(self.client_stall_ms),
            100,
            60_000,
        );
        check.range(
            "igtl.max_plan_change_mm",
            self.max_plan_change_mm,
            0.1,
            50.0,
        );
        check.range(
            "igtl.max_plan_change_deg",
            self.max_plan_change_deg,
            0.1,
            45.0,
        );
        let named = self.devices.named();
        for (i, (key, name)) in named.iter().enumerate() {
            check.require(
                &format!("igtl.devices.{key}"),
                !name.is_empty()
                    && name.len() <= 20
                    && name.bytes().all(|b| (0x20..0x7f).contains(&b)),
                format!("expected 1 to 20 characters of printable ASCII, found {name:?}"),
            );
            if let Some((other, _)) = named[..i].iter().find(|(_, n)| n == name) {
                check.fail(
                    format!("igtl.devices.{key}"),
                    format!("{name:?} is already the name of igtl.devices.{other}"),
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;

    fn parse(text: &str) -> Result<IgtlConfig, String> {
        let c: IgtlConfig = toml::from_str(text).map_err(|e| e.to_string())?;
        let mut check = Check::new(Path::new("test.toml"));
        c.validate(&mut check);
        check.finish().map_err(|e| e.to_string())?;
        Ok(c)
    }

    #[test]
    fn an_empty_section_is_the_defaults_and_off() {
        let c = parse("").unwrap();
        assert_eq!(c, IgtlConfig::default());
        assert!(!c.enabled);
        assert!(
            !c.accept_plans,
            "plans from the network are refused by default"
        );
        assert_eq!((c.port, c.bind_ip()), (18944, IpAddr::from([127, 0, 0, 1])));
        assert_eq!(c.period_ns(), 16_666_666);
    }

    #[test]
    fn every_key_parses() {
        let c = parse(
            "enabled = true\nbind = \"0.0.0.0\"\nport = 18945\nrate_hz = 30\nplan_updates = false\n\
             max_clients = 2\nclient_queue_kib = 64\nclient_stall_ms = 500\n\
             accept_plans = true\nmax_plan_change_mm = 2.5\nmax_plan_change_deg = 3\n\
             [devices]\ntarget = \"T\"\ncommanded = \"C\"\nactual = \"A\"\nstatus = \"S\"\nplan = \"P\"\n",
        )
        .unwrap();
        assert!(c.enabled && !c.plan_updates && c.accept_plans);
        assert_eq!((c.max_plan_change_mm, c.max_plan_change_deg), (2.5, 3.0));
        assert_eq!(c.bind_ip(), IpAddr::from([0, 0, 0, 0]));
        assert_eq!(
            (c.port, c.max_clients, c.client_queue_kib, c.client_stall_ms),
            (18945, 2, 64, 500)
        );
        assert_eq!(c.devices.plan, "P");
    }

    #[test]
    fn bad_values_name_their_key() {
        let e = parse("bind = \"localhost\"").unwrap_err();
        assert!(e.contains("igtl.bind") && e.contains("IP address"), "{e}");
        let e = parse("rate_hz = 0").unwrap_err();
        assert!(e.contains("igtl.rate_hz"), "{e}");
        let e = parse("max_plan_change_mm = 100").unwrap_err();
        assert!(e.contains("igtl.max_plan_change_mm"), "{e}");
        let e = parse("port = 0").unwrap_err();
        assert!(e.contains("igtl.port"), "{e}");
        let e = parse("[devices]\nplan = \"a-name-longer-than-20\"").unwrap_err();
        assert!(e.contains("igtl.devices.plan"), "{e}");
        let e = parse("[devices]\nplan = \"ImplantTarget\"").unwrap_err();
        assert!(
            e.contains("igtl.devices.plan") && e.contains("igtl.devices.target"),
            "{e}"
        );
        assert!(parse("rate = 3").unwrap_err().contains("unknown field"));
    }
}
