//! One outgoing message encoded for each header version a client may speak.
//!
//! The OpenIGTLink library before version 3 (Debian's `libopenigtlink` 1.11, and clients
//! built on it) refuses a header of version 2, so the server speaks version 1 to a client
//! until that client sends a message of version 2 itself, as PLUS and the 3.x library's
//! server do ([`crate::clients`] tracks which). A version 1 frame has no extended header,
//! hence no `MESSAGE_ID` and no metadata.

use crate::wire::{EncodeError, Message, encode};

/// A message's bytes in header version 1 and in version 2.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    v1: Vec<u8>,
    v2: Vec<u8>,
}

impl Frame {
    /// Encodes `message` in both header versions (its own `version` field is ignored).
    pub fn encode(message: &Message) -> Result<Frame, EncodeError> {
        let mut m = message.clone();
        m.version = 2;
        let v2 = encode(&m)?;
        m.version = 1;
        m.message_id = 0;
        let v1 = encode(&m)?;
        Ok(Frame { v1, v2 })
    }

    /// No bytes: queued for nobody (what a message the encoder refused becomes).
    pub fn empty() -> Frame {
        Frame {
            v1: Vec::new(),
            v2: Vec::new(),
        }
    }

    /// The bytes for a client that speaks header version `version` (1 below 2).
    pub fn for_version(&self, version: u16) -> &[u8] {
        if version >= 2 { &self.v2 } else { &self.v1 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::{Content, DeviceName, decode};

    #[test]
    fn each_version_decodes_to_the_same_content_and_only_version_2_keeps_the_id() {
        let message = Message {
            version: 2,
            device: DeviceName::new("ImplantTarget").unwrap(),
            timestamp: 0x0102_0304_0506_0708,
            message_id: 42,
            content: Content::Transform([
                1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 5.0, 6.0, 7.0,
            ]),
        };
        let frame = Frame::encode(&message).unwrap();
        let (v1, used) = decode(frame.for_version(1), 1 << 16).unwrap();
        assert_eq!(used, frame.for_version(1).len());
        assert_eq!(v1.version, 1);
        assert_eq!(v1.message_id, 0);
        assert_eq!(
            (v1.content, v1.device, v1.timestamp),
            (
                message.content.clone(),
                message.device.clone(),
                message.timestamp
            )
        );
        // Version 1 body: the 48 content bytes alone.
        assert_eq!(frame.for_version(1).len(), 58 + 48);
        let (v2, _) = decode(frame.for_version(2), 1 << 16).unwrap();
        assert_eq!(v2, message);
        assert_eq!(frame.for_version(0), frame.for_version(1));
        assert_eq!(frame.for_version(3), frame.for_version(2));
    }
}
