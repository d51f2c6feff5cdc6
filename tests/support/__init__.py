"""Helpers shared by the test files (``from tests.support.sampling import face_or_inside``)."""
