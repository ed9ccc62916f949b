"""Stand-ins for hardware: emulators, simulator, replay. Never imported by a component."""
