"""The whole-day optimum: one NLP over the remaining day on the NMPC's model,
transcription and constraints, solved from the NMPC's closed-loop day (or coarse to fine from
the baseline) and then with a lighter regulariser, and flown again by the vehicle's
autopilot on the truth (``gcs-planner optimize-day``)."""
