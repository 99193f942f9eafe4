# placeholder until the narrow-phase probes land
def _placeholder():
    return None
