"""The ``contact-skills`` command line."""

from contact_skills.cli.app import app

__all__ = ["app"]
