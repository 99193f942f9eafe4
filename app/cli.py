def main(argv=None):
    raise SystemExit("pancoat: CLI not written yet")
