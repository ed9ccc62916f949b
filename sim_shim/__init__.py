"""Everything that stands in for hardware: MCAP replay, the simulator, the ArduSub and Sonar 3D-15
emulators, ground truth. No component imports this package."""
