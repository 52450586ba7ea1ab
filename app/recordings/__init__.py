"""Recordings made by the service: the ``recording`` job, the files, their size budget."""
