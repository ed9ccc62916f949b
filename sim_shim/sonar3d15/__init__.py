"""Water Linked Sonar 3D-15 emulator: HTTP integration API, UDP RIP2 packets, recording or provider images.

Embed it with `Sonar3D15Emulator(source).start()`; implement `provider.RangeImageProvider` to feed it.
"""
