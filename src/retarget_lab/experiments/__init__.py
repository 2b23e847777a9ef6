"""One run, the paper's searches, the job side of sweeps, the option declarations and provenance."""
