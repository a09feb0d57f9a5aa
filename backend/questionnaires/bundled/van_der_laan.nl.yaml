# steerlab's own Nederlands wording of van_der_laan (bundled; its source says whose).
# The same format as a lab's wording file (backend/questionnaires/wordings.py),
# checked and applied by the same code; a lab's file for this questionnaire and
# language takes its place.
questionnaire: van_der_laan
language: nl
source: 'ours (steerlab''s translation; the scale''s original is Dutch and is published by
  its authors at hfes-europe.org/accept, but its text is not bundled: use it for a study in
  Dutch).'
title: Uw oordeel over de stuurondersteuning
instructions: Geef uw oordeel over de ondersteuning die u in het stuur voelde tijdens de rit
  die u zojuist heeft gereden. Kruis op elke regel één vakje aan.
items:
  item_1:
    prompt: nuttig … nutteloos
    anchors:
    - nuttig
    - nutteloos
  item_2:
    prompt: prettig … onprettig
    anchors:
    - prettig
    - onprettig
  item_3:
    prompt: slecht … goed
    anchors:
    - slecht
    - goed
  item_4:
    prompt: leuk … vervelend
    anchors:
    - leuk
    - vervelend
  item_5:
    prompt: effectief … overbodig
    anchors:
    - effectief
    - overbodig
  item_6:
    prompt: irritant … sympathiek
    anchors:
    - irritant
    - sympathiek
  item_7:
    prompt: behulpzaam … waardeloos
    anchors:
    - behulpzaam
    - waardeloos
  item_8:
    prompt: ongewenst … gewenst
    anchors:
    - ongewenst
    - gewenst
  item_9:
    prompt: alertheid verhogend … slaapverwekkend
    anchors:
    - alertheid verhogend
    - slaapverwekkend
