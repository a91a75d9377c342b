"""Plain state of the screens, without Textual: what a screen shows and edits, unit-tested without an app."""
