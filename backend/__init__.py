"""HARP mission-control server and the harp command."""
