# steerlab's own Nederlands wording of nausea (bundled; its source says whose).
# The same format as a lab's wording file (backend/questionnaires/wordings.py),
# checked and applied by the same code; a lab's file for this questionnaire and
# language takes its place.
questionnaire: nausea
language: nl
source: ours (steerlab's translation; no published translation exists).
title: Hoe voelt u zich?
instructions: Kies de beschrijving die het best past bij hoe u zich nu voelt.
items:
  level:
    prompt: Hoe misselijk voelt u zich nu?
    options:
      1: Geen misselijkheid, geen problemen
      2: Enig ongemak, maar geen specifieke klachten
      3: Vage klachten (duizeligheid, warmte, hoofdpijn, maaggevoel), maar niet misselijk
      4: Een beetje misselijk
      5: Erg misselijk
      6: Overgeven
