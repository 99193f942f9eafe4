# placeholder until the engine lands
def _placeholder():
    return None
