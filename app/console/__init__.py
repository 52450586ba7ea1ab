"""What the command line shows on the terminal besides its results: progress bars."""
