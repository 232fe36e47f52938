"""The differential conformance suite: the same client flows against the emulator and a real
PX4 (docs/conformance.md)."""
