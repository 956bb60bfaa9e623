//! Which requests the page's server answers, a pure function of the request's method, path
//! and headers (docs/operator.md, "Security"):
//!
//! - the page and its state: `GET /`, `/operator.css`, `/operator.js`, `/api/state`;
//! - the safe directions only: `POST /api/hold`, `POST /api/disarm`. There is no path that
//!   arms, resets, registers, steps or accepts a plan: such a request is 404 like any
//!   unknown path, and a known path with another method is 405;
//! - every request names this host in `Host` (loopback, or the bound address): a page
//!   elsewhere that rebinds its name to 127.0.0.1 is refused (403);
//! - a POST must be one no other web page can send without the browser asking first: it
//!   carries [`ACTION_HEADER`] and a JSON content type (a cross-origin page's fetch with
//!   either is preflighted, and the server answers no preflight), and an `Origin`, when
//!   the browser sends one, that is this page's own. Anything else is 403 and changes
//!   nothing.

use dynreg_messages::ControlOp;

/// The header the page's buttons send with a POST (any value but empty).
pub const ACTION_HEADER: &str = "X-Dynreg-Operator";

/// What a request is for, once admitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Route {
    /// The page (`index.html`).
    Page,
    /// Its style sheet.
    Css,
    /// Its script.
    Js,
    /// The state document.
    State,
    /// A button: the gate's control operation (Hold or Disarm only).
    Action(ControlOp),
}

/// Why a request is refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// No such path (404).
    NotFound,
    /// The path is known, the method is not its (405); `allow` names the one it takes.
    MethodNotAllowed {
        /// The method the path takes.
        allow: &'static str,
    },
    /// `Host` is not this host (403).
    ForeignHost,
    /// A POST without [`ACTION_HEADER`] or a JSON content type (403).
    NotFromThePage,
    /// A POST whose `Origin` is not this page's (403).
    ForeignOrigin,
}

impl Refusal {
    /// The HTTP status code.
    pub fn status(self) -> u16 {
        match self {
            Refusal::NotFound => 404,
            Refusal::MethodNotAllowed { .. } => 405,
            Refusal::ForeignHost | Refusal::NotFromThePage | Refusal::ForeignOrigin => 403,
        }
    }

    /// What the response body says.
    pub fn message(self) -> &'static str {
        match self {
            Refusal::NotFound => "no such page (the operator page offers hold and disarm only)",
            Refusal::MethodNotAllowed { .. } => "method not allowed",
            Refusal::ForeignHost => "the Host header does not name this host",
            Refusal::NotFromThePage => {
                "refused: a request that changes state must come from the operator page \
                 (X-Dynreg-Operator header and a JSON body)"
            }
            Refusal::ForeignOrigin => "refused: the request comes from another origin",
        }
    }
}

/// The parts of a request the guard judges.
#[derive(Debug, Clone, Copy, Default)]
pub struct Request<'a> {
    /// `GET`, `POST`, ...
    pub method: &'a str,
    /// The path with its query.
    pub url: &'a str,
    /// `Host`, if sent.
    pub host: Option<&'a str>,
    /// `Origin`, if sent.
    pub origin: Option<&'a str>,
    /// `Content-Type`, if sent.
    pub content_type: Option<&'a str>,
    /// [`ACTION_HEADER`], if sent.
    pub action_header: Option<&'a str>,
}

/// The host names the page answers to: loopback names and the address it is bound to.
#[derive(Debug, Clone)]
pub struct Guard {
    port: u16,
    /// The bound address as a URL host (`127.0.0.1`, `[::1]`, `192.0.2.7`).
    bound: String,
}

impl Guard {
    /// A guard for a server bound to `addr`.
    pub fn new(addr: std::net::SocketAddr) -> Self {
        let bound = match addr.ip() {
            std::net::IpAddr::V4(ip) => ip.to_string(),
            std::net::IpAddr::V6(ip) => format!("[{ip}]"),
        };
        Self {
            port: addr.port(),
            bound,
        }
    }

    /// True when `host` (a `Host` value, `name[:port]`) names this server.
    fn is_this_host(&self, host: &str) -> bool {
        let host = host.trim().to_ascii_lowercase();
        let (name, port) = match host.rsplit_once(':') {
            // An IPv6 literal's colons are inside brackets.
            Some((n, p)) if !p.contains(']') => (n.to_owned(), Some(p.to_owned())),
            _ => (host.clone(), None),
        };
        if port.is_some_and(|p| p != self.port.to_string()) {
            return false;
        }
        matches!(name.as_str(), "127.0.0.1" | "localhost" | "[::1]") || name == self.bound
    }

    /// True when `origin` (`scheme://host[:port]`) is this page's.
    fn is_this_origin(&self, origin: &str) -> bool {
        origin
            .strip_prefix("http://")
            .is_some_and(|host| !host.contains('/') && self.is_this_host(host))
    }

    /// Where `r` goes, or why it is refused.
    pub fn judge(&self, r: &Request<'_>) -> Result<Route, Refusal> {
        if !r.host.is_some_and(|h| self.is_this_host(h)) {
            return Err(Refusal::ForeignHost);
        }
        let path = r.url.split(['?', '#']).next().unwrap_or("");
        let (route, method) = match path {
            "/" | "/index.html" => (Route::Page, "GET"),
            "/operator.css" => (Route::Css, "GET"),
            "/operator.js" => (Route::Js, "GET"),
            "/api/state" => (Route::State, "GET"),
            "/api/hold" => (Route::Action(ControlOp::Hold), "POST"),
            "/api/disarm" => (Route::Action(ControlOp::Disarm), "POST"),
            _ => return Err(Refusal::NotFound),
        };
        let allowed = r.method == method || (method == "GET" && r.method == "HEAD");
        if !allowed {
            return Err(Refusal::MethodNotAllowed { allow: method });
        }
        if let Route::Action(_) = route {
            let json = r.content_type.is_some_and(|c| {
                c.split(';')
                    .next()
                    .is_some_and(|m| m.trim().eq_ignore_ascii_case("application/json"))
            });
            if !json || r.action_header.is_none_or(|v| v.trim().is_empty()) {
                return Err(Refusal::NotFromThePage);
            }
            if r.origin.is_some_and(|o| !self.is_this_origin(o)) {
                return Err(Refusal::ForeignOrigin);
            }
        }
        Ok(route)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn guard() -> Guard {
        Guard::new("127.0.0.1:8480".parse().unwrap())
    }

    fn post(url: &str) -> Request<'_> {
        Request {
            method: "POST",
            url,
            host: Some("127.0.0.1:8480"),
            origin: Some("http://127.0.0.1:8480"),
            content_type: Some("application/json"),
            action_header: Some("1"),
        }
    }

    fn get(url: &str) -> Request<'_> {
        Request {
            method: "GET",
            url,
            host: Some("localhost:8480"),
            ..Request::default()
        }
    }

    #[test]
    fn the_page_and_its_state_are_served() {
        let g = guard();
        assert_eq!(g.judge(&get("/")), Ok(Route::Page));
        assert_eq!(g.judge(&get("/api/state?t=1")), Ok(Route::State));
        assert_eq!(g.judge(&get("/operator.js")), Ok(Route::Js));
        assert_eq!(
            g.judge(&post("/api/hold")),
            Ok(Route::Action(ControlOp::Hold))
        );
        assert_eq!(
            g.judge(&post("/api/disarm")),
            Ok(Route::Action(ControlOp::Disarm))
        );
    }

    #[test]
    fn nothing_that_starts_motion_is_there() {
        let g = guard();
        for path in [
            "/api/arm",
            "/api/reset",
            "/api/register",
            "/api/step",
            "/api/plan-accept",
            "/api/mode",
        ] {
            assert_eq!(g.judge(&post(path)), Err(Refusal::NotFound), "{path}");
        }
        assert_eq!(
            g.judge(&get("/api/hold")),
            Err(Refusal::MethodNotAllowed { allow: "POST" })
        );
        let put = Request {
            method: "PUT",
            ..post("/api/disarm")
        };
        assert_eq!(put.method, "PUT");
        assert_eq!(g.judge(&put).unwrap_err().status(), 405);
        let options = Request {
            method: "OPTIONS",
            ..post("/api/hold")
        };
        assert_eq!(g.judge(&options).unwrap_err().status(), 405, "no preflight");
    }

    #[test]
    fn a_post_another_page_could_send_is_403() {
        let g = guard();
        // A form post: no header, a simple content type.
        let form = Request {
            content_type: Some("application/x-www-form-urlencoded"),
            action_header: None,
            ..post("/api/hold")
        };
        assert_eq!(g.judge(&form), Err(Refusal::NotFromThePage));
        let no_header = Request {
            action_header: None,
            ..post("/api/hold")
        };
        assert_eq!(g.judge(&no_header).unwrap_err().status(), 403);
        let text = Request {
            content_type: Some("text/plain"),
            ..post("/api/disarm")
        };
        assert_eq!(g.judge(&text), Err(Refusal::NotFromThePage));
        let foreign = Request {
            origin: Some("http://evil.example"),
            ..post("/api/hold")
        };
        assert_eq!(g.judge(&foreign), Err(Refusal::ForeignOrigin));
        let other_port = Request {
            origin: Some("http://127.0.0.1:9999"),
            ..post("/api/hold")
        };
        assert_eq!(g.judge(&other_port), Err(Refusal::ForeignOrigin));
        let null = Request {
            origin: Some("null"),
            ..post("/api/hold")
        };
        assert_eq!(g.judge(&null), Err(Refusal::ForeignOrigin));
        // Without an Origin (curl, a test): the header and content type suffice.
        let curl = Request {
            origin: None,
            content_type: Some("application/json; charset=utf-8"),
            ..post("/api/hold")
        };
        assert!(g.judge(&curl).is_ok());
    }

    #[test]
    fn a_foreign_host_is_refused_even_for_the_page() {
        let g = guard();
        for host in [
            None,
            Some("evil.example:8480"),
            Some("127.0.0.1:8481"),
            Some("127.0.0.2:8480"),
        ] {
            let r = Request { host, ..get("/") };
            assert_eq!(g.judge(&r), Err(Refusal::ForeignHost), "{host:?}");
        }
        assert!(
            g.judge(&Request {
                host: Some("[::1]:8480"),
                ..get("/")
            })
            .is_ok()
        );
        assert!(
            g.judge(&Request {
                host: Some("LOCALHOST"),
                ..get("/")
            })
            .is_ok()
        );
        let v6 = Guard::new("[::1]:8480".parse().unwrap());
        assert!(
            v6.judge(&Request {
                host: Some("[::1]:8480"),
                ..get("/")
            })
            .is_ok()
        );
        let remote = Guard::new("192.0.2.7:8480".parse().unwrap());
        assert!(
            remote
                .judge(&Request {
                    host: Some("192.0.2.7:8480"),
                    ..get("/")
                })
                .is_ok()
        );
    }
}
