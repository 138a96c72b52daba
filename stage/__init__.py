"""Motorized stage: the Thorlabs APT protocol, a KDC101 driver over pyserial and a simulated controller."""
