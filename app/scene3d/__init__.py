"""The viser 3D scene: the server's lifecycle (:mod:`.server`) and its nodes (:mod:`.build`)."""
