//! Which controller the bridge obeys: one Zenoh session, not a name. The first session to
//! declare the controller's liveliness token is followed; another session's token of the same
//! name is a duplicate (logged, ignored); commands from any other session are dropped and
//! counted; the followed session's token going away stops the robot even while a duplicate is
//! still there, and only a token declared after that loss (a controller started again) is
//! followed next. Without the secure mesh a session can claim another's id; this holds against
//! a second controller started by mistake and against an impostor that does not copy the id.

use std::collections::BTreeSet;

/// What a liveliness change means for the bridge.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TokenEvent {
    /// This session is now the controller the bridge obeys.
    Followed(String),
    /// Another session declared the controller's name while one is followed: ignored.
    Duplicate(String),
    /// The followed session is gone: stop.
    Lost(String),
    /// A session that was not followed is gone.
    OtherGone(String),
}

/// The followed controller session and the duplicates seen.
#[derive(Debug, Clone, Default)]
pub struct Follow {
    followed: Option<String>,
    duplicates: BTreeSet<String>,
}

impl Follow {
    /// A token of `session` appeared.
    pub fn token_put(&mut self, session: &str) -> TokenEvent {
        match &self.followed {
            Some(f) if f == session => TokenEvent::Followed(session.to_string()),
            Some(_) => {
                self.duplicates.insert(session.to_string());
                TokenEvent::Duplicate(session.to_string())
            }
            None if self.duplicates.contains(session) => {
                // A duplicate seen before the loss is not promoted by a repeated announcement.
                TokenEvent::Duplicate(session.to_string())
            }
            None => {
                self.followed = Some(session.to_string());
                TokenEvent::Followed(session.to_string())
            }
        }
    }

    /// The token of `session` went away.
    pub fn token_gone(&mut self, session: &str) -> TokenEvent {
        if self.followed.as_deref() == Some(session) {
            self.followed = None;
            TokenEvent::Lost(session.to_string())
        } else {
            self.duplicates.remove(session);
            TokenEvent::OtherGone(session.to_string())
        }
    }

    /// A command from `source` (the sender id its sample carries) is the followed controller's.
    pub fn accepts(&self, source: Option<&str>) -> bool {
        matches!((&self.followed, source), (Some(f), Some(s)) if f == s)
    }

    /// The followed session.
    pub fn followed(&self) -> Option<&str> {
        self.followed.as_deref()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_session_is_followed_and_an_impostor_is_ignored() {
        let mut f = Follow::default();
        assert!(!f.accepts(Some("a")), "no controller yet");
        assert_eq!(f.token_put("a"), TokenEvent::Followed("a".into()));
        assert!(f.accepts(Some("a")));
        assert_eq!(f.token_put("b"), TokenEvent::Duplicate("b".into()));
        assert!(!f.accepts(Some("b")), "the impostor's commands");
        assert!(!f.accepts(None), "commands that name no sender");
        // The controller dies: stop, though b's token of the same name is there.
        assert_eq!(f.token_gone("a"), TokenEvent::Lost("a".into()));
        assert!(!f.accepts(Some("a")) && !f.accepts(Some("b")));
        // b announcing again is not enough.
        assert_eq!(f.token_put("b"), TokenEvent::Duplicate("b".into()));
        assert!(!f.accepts(Some("b")));
        // The controller started again (a new session) is followed.
        assert_eq!(f.token_put("c"), TokenEvent::Followed("c".into()));
        assert!(f.accepts(Some("c")));
        assert_eq!(f.token_gone("b"), TokenEvent::OtherGone("b".into()));
        assert_eq!(f.followed(), Some("c"));
    }
}
