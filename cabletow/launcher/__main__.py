"""``python -m cabletow.launcher ...`` = ``cabletow sim ...``."""

from cabletow.cli_sim import sim_command

if __name__ == "__main__":
    sim_command(prog_name="cabletow sim")
