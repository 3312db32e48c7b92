# A catalogue file: what `python -m pharmapick.catalogue check docs/examples/catalogue.yaml` reads, and what a scene's
# `catalogue:` list holds (conf/env/multi_drug_heldout.yaml is one). Every field: docs/stock.md, "A catalogue file".
# Sizes in millimetres, lying flat (length >= width, height the smallest side), mass in grams, colours RGB in 0..1.
catalogue:
  # An uncoded pack (no GS1 DataMatrix printed): identified by the detector alone.
  - name: ibuprofen_200
    size_mm: [90.0, 50.0, 20.0]
    mass_g: 30.0
    color: [0.95, 0.95, 0.95]        # the carton
    label_color: [0.85, 0.2, 0.15]   # the label panel on the top face
  # A coded pack: a GTIN-13 or GTIN-14 with its GS1 check digit, and the lots in stock (batch, expiry YYYY-MM-DD).
  # catalogue=generated's packs all look like this; FEFO picks the earliest unexpired lot in view.
  - name: amoxicillin_500
    size_mm: [120.0, 60.0, 25.0]
    mass_g: 48.0
    color: [0.9, 0.92, 0.97]
    label_color: [0.1, 0.35, 0.7]
    stripe_color: [0.9, 0.75, 0.1]   # optional (default dark grey [0.1, 0.1, 0.1])
    gtin: "4000000000013"            # quoted: a GTIN is a string of digits, leading zeros kept
    lots:
      - {batch: AMX2401, expiry: "2027-06-30"}
      - {batch: AMX2407, expiry: "2028-01-31"}
