"""Sensor drivers (Raspberry Pi hardware) behind the small interfaces in :mod:`drone_agent.sensors.base`."""
