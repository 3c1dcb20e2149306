"""The command line: argparse options and their conversion into specifications, in one place."""
