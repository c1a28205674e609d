"""A person's life cycle around the per-frame fit (all our additions to the paper, which finds people
by motion and keeps one body per label):

- :mod:`.acquisition`: when a label is taken for a person, where they walk, and people standing or
  seated still from the first frame (woken from the background, kept only if a body explains them);
- :mod:`.sizing`: the body built from the label's first frames, grown and re-measured while tracked;
- :mod:`.recovery`: when a body is started again from its label (paused too long, astray, facing
  away from where it walks, explaining its pixels poorly);
- :mod:`.reid`: a person whose label is lost keeps their ID and body for a new label near them.

The per-frame steps that use them are :meth:`occlupose.tracker.Tracker.step` and
:meth:`occlupose.person.PersonTracker.step`; the reasons and measurements are in docs/decisions.md.
"""
