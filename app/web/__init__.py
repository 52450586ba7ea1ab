"""The HTTP side of the service: app factory and lifespan, REST, WebSocket, auth, JSON."""
