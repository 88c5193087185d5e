# The trained networks shipped with selseg (selseg.model.zoo; `selseg models` lists them).
# NAME: {file: NAME.safetensors (beside this file), sha256: of the file (checked on every load),
#        summary: one line, config: the config that trains it, card: its model card,
#        figures: headline figures (their regimes in the card)}
{}
