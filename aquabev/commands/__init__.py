"""Command groups of the `aquabev` CLI, in --help order. A new group is a module here with register()."""

COMMAND_MODULES: list[str] = [
    "config",
    "stack",  # up, down
    "operator",  # status, start, abort, pause, resume
    "recording",  # record, recover, replay
    "sim",  # sim <subcommand>: emulators, worlds, datasets
    "perception",  # train, eval, export
]
