//! The wire types as bytes: what a recording stores of each message, and how a reader gets
//! the types back. A recording holds each message's whole `#[repr(C)]` struct, bit for bit as
//! it lay in shared memory, so it replays exactly and any reader decodes it with the generated
//! C header or Python mirror.

use anyhow::bail;
use hatn_types::{Heartbeat, PerceptionSnapshot, PredictionFrame};
use iceoryx2::prelude::ZeroCopySend;

mod sealed {
    pub trait Sealed {}
    impl Sealed for hatn_types::PerceptionSnapshot {}
    impl Sealed for hatn_types::PredictionFrame {}
    impl Sealed for hatn_types::Heartbeat {}
}

/// A payload type of hatnd's services: plain old data without padding, every bit pattern a
/// valid value (integers and floats only; hatn-types asserts the sizes that rule out padding).
pub trait Wire: ZeroCopySend + sealed::Sealed + Sized {
    /// The name of the type's struct in the generated C header.
    const C_STRUCT: &'static str;

    /// The iceoryx2 type name, layout version included (`hatn.PredictionFrame.v4`).
    fn wire_name() -> &'static str {
        // SAFETY: the derive returns the literal of the type's `#[type_name]` attribute; the
        // call has no other effect.
        unsafe { <Self as ZeroCopySend>::type_name() }
    }

    /// The value's bytes as they lie in shared memory.
    fn as_bytes(&self) -> &[u8] {
        // SAFETY: `Self` has no padding and is fully initialised (loaned samples are
        // initialised in place before they are sent), so all its bytes may be read.
        unsafe { std::slice::from_raw_parts((self as *const Self).cast::<u8>(), size_of::<Self>()) }
    }

    /// A copy of `bytes` on the heap (frames are far too large for the stack).
    fn from_bytes(bytes: &[u8]) -> anyhow::Result<Box<Self>> {
        if bytes.len() != size_of::<Self>() {
            bail!(
                "a {} message of {} bytes (this build's layout has {})",
                Self::wire_name(),
                bytes.len(),
                size_of::<Self>()
            );
        }
        // SAFETY: every bit pattern, all-zero included, is a valid `Self` (see the trait), so
        // the zeroed box is initialised, and then overwritten by exactly `size_of::<Self>()`
        // bytes from a slice that does not overlap it.
        unsafe {
            let mut b = Box::<Self>::new_zeroed().assume_init();
            std::ptr::copy_nonoverlapping(
                bytes.as_ptr(),
                (&mut *b as *mut Self).cast::<u8>(),
                size_of::<Self>(),
            );
            Ok(b)
        }
    }

    /// An all-zero value on the heap.
    fn zeroed() -> Box<Self> {
        // SAFETY: every bit pattern, all-zero included, is a valid `Self` (see the trait).
        unsafe { Box::<Self>::new_zeroed().assume_init() }
    }

    /// A heap copy of a value (a sample borrowed from shared memory).
    fn boxed_copy(&self) -> Box<Self> {
        // SAFETY: as for `from_bytes`: the zeroed box is a valid `Self`, overwritten whole.
        unsafe {
            let mut b = Box::<Self>::new_zeroed().assume_init();
            std::ptr::copy_nonoverlapping(self, &mut *b, 1);
            b
        }
    }
}

impl Wire for PerceptionSnapshot {
    const C_STRUCT: &'static str = "hatn_PerceptionSnapshot";
}

impl Wire for PredictionFrame {
    const C_STRUCT: &'static str = "hatn_PredictionFrame";
}

impl Wire for Heartbeat {
    const C_STRUCT: &'static str = "hatn_Heartbeat";
}

/// The layout version a wire type name ends with (`hatn.PredictionFrame.v4` → 4).
pub fn layout_of(type_name: &str) -> Option<u32> {
    type_name.rsplit_once(".v")?.1.parse().ok()
}

/// The type name without its version (`hatn.PredictionFrame.v4` → `hatn.PredictionFrame`).
pub fn unversioned(type_name: &str) -> &str {
    type_name.rsplit_once(".v").map_or(type_name, |(t, _)| t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bytes_round_trip() {
        let mut hb = Heartbeat {
            ticks: 42,
            instance: 7,
            ..Default::default()
        };
        hb.pid = 9;
        let back = Heartbeat::from_bytes(hb.as_bytes()).unwrap();
        assert_eq!(*back, hb);
        assert!(Heartbeat::from_bytes(&hb.as_bytes()[1..]).is_err());
        let v = hatn_types::LAYOUT_VERSION;
        assert_eq!(
            PredictionFrame::wire_name(),
            format!("hatn.PredictionFrame.v{v}")
        );
        assert_eq!(layout_of(PredictionFrame::wire_name()), Some(v));
        assert_eq!(unversioned("hatn.Heartbeat.v12"), "hatn.Heartbeat");
    }
}
