# steerlab's own Deutsch wording of nausea (bundled; its source says whose).
# The same format as a lab's wording file (backend/questionnaires/wordings.py),
# checked and applied by the same code; a lab's file for this questionnaire and
# language takes its place.
questionnaire: nausea
language: de
source: ours (steerlab's translation; no published translation exists).
title: Wie fühlen Sie sich?
instructions: Wählen Sie die Beschreibung, die am besten dazu passt, wie Sie sich gerade fühlen.
items:
  level:
    prompt: Wie übel ist Ihnen gerade?
    options:
      1: Keine Übelkeit, keine Beschwerden
      2: Etwas Unbehagen, aber keine bestimmten Beschwerden
      3: Vage Beschwerden (Schwindel, Wärme, Kopfschmerzen, Magengefühl), aber keine Übelkeit
      4: Leichte Übelkeit
      5: Starke Übelkeit
      6: Erbrechen
