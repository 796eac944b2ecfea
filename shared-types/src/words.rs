//! iceoryx2's errors as words an operator reads.

/// An iceoryx2 error as words: its innermost variant, `DoesNotExist` as "does not exist".
/// Their `Display` is their `Debug` with the type's name (`PublishSubscribeOpenOrCreateError::
/// PublishSubscribeOpenError(DoesNotExist)`), which says nothing to an operator.
pub fn words(e: &dyn std::fmt::Debug) -> String {
    let debug = format!("{e:?}");
    let inner = debug.trim_end_matches(')');
    let inner = inner.rsplit('(').next().unwrap_or(inner);
    let inner = inner.rsplit("::").next().unwrap_or(inner);
    let mut out = String::with_capacity(inner.len() + 8);
    for (i, c) in inner.chars().enumerate() {
        if c.is_ascii_uppercase() {
            if i > 0 {
                out.push(' ');
            }
            out.push(c.to_ascii_lowercase());
        } else {
            out.push(c);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::service::builder::publish_subscribe::{
        PublishSubscribeCreateError, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
    };

    #[test]
    fn iceoryx2_errors_read_as_words() {
        let e = PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
            PublishSubscribeOpenError::DoesNotExist,
        );
        assert_eq!(words(&e), "does not exist");
        assert_eq!(
            words(&PublishSubscribeCreateError::InsufficientPermissions),
            "insufficient permissions"
        );
        // Some print their type's name before the variant.
        struct Named;
        impl std::fmt::Debug for Named {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("NodeCreationFailure::InternalError")
            }
        }
        assert_eq!(words(&Named), "internal error");
    }
}
