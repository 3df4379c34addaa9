"""``gcs-planner survey``: the surveillance mission of Hosseini & Mesbahi 2013 (eqs. 13-17) as
one whole-mission NLP on the project's aircraft model (docs/survey.md)."""
