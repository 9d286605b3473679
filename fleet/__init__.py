"""HARP fleet: the adapter contract, the paper's control laws, the simulated team and MAVLink."""
