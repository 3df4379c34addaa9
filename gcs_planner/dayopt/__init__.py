"""The whole-day optimum (issue 10): one NLP over the remaining day on the NMPC's model,
transcription and constraints, solved coarse to fine, and flown again by the vehicle's
autopilot on the truth (``gcs-planner optimize-day``)."""
