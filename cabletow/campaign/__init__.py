"""Campaigns: many randomized full missions (``cabletow campaign SPEC --out DIR``).

:mod:`~cabletow.campaign.spec` reads and checks the TOML spec and draws each run's
parameters; :mod:`~cabletow.campaign.execute` runs one mission through `cabletow sim`;
:mod:`~cabletow.campaign.run` schedules them on local workers or as Ray tasks and keeps what
finished; :mod:`~cabletow.campaign.report` writes the campaign's page.
"""
