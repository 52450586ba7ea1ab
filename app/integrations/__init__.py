"""Connections from the service to other systems (MQTT, Home Assistant discovery)."""
