"""Learning a correction to the nominal linearizing law (thesis Chapter 4)."""
