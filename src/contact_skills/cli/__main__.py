"""``python -m contact_skills.cli``: the ``contact-skills`` command without its script."""

from contact_skills.cli import app

app()
