"""Command groups of the `aquabev` CLI, in --help order. A new group is a module here with register()."""

COMMAND_MODULES: list[str] = [
    "config",
    "dryrun",  # dry-run: the whole loop against the simulator
    "bench",  # bench nav: the navigation table
    "stack",  # up, down
    "auth",  # auth init: the bus credentials file
    "operator",  # status, start, abort, pause, resume
    "mission",  # mission pool: preflight, start, live view, abort
    "recording",  # record, recover, replay
    "view",  # the live view (Foxglove)
    "sim",  # sim <subcommand>: emulators, worlds, datasets
    "vehicle",  # vehicle inspect
    "sonar",  # sonar inspect, sonar to-mcap
    "perception",  # train, eval, export
    "dataset",  # dataset from-recording: labels from the sonar
]
