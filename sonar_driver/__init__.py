"""Water Linked Sonar 3D-15 driver: HTTP configuration, UDP range images (on `wlsonar`), points on the bus."""
