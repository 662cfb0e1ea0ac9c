"""The desk client: Xbox/keyboard driving, the live view with the lane overlay, telemetry (docs/client.md)."""
