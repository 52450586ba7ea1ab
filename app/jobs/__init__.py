"""Long work as jobs: accepted at once (202), followed at ``/api/jobs/{id}``, one of a kind
at a time, cancellable, cancelled on shutdown. See ``manager.py`` and ``background.py``."""
