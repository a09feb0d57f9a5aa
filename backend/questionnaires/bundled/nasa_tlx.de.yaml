# steerlab's own Deutsch wording of nasa_tlx (bundled; its source says whose).
# The same format as a lab's wording file (backend/questionnaires/wordings.py),
# checked and applied by the same code; a lab's file for this questionnaire and
# language takes its place.
questionnaire: nasa_tlx
language: de
source: ours (steerlab's translation; the subscale names follow the published German NASA-TLX
  of Pfendler (1990), Zeitschrift für Arbeitswissenschaft 44, 158-163, whose item texts are
  not bundled).
title: NASA Task Load Index
instructions: Bitte bewerten Sie die Fahrt, die Sie gerade beendet haben, auf jeder der sechs
  Skalen, indem Sie die Linie an der Stelle markieren, die Ihrer Erfahrung am besten entspricht.
items:
  mental_demand:
    prompt: 'Geistige Anforderungen: Wie geistig anspruchsvoll war die Aufgabe?'
    anchors:
    - Gering
    - Hoch
  physical_demand:
    prompt: 'Körperliche Anforderungen: Wie körperlich anspruchsvoll war die Aufgabe?'
    anchors:
    - Gering
    - Hoch
  temporal_demand:
    prompt: 'Zeitliche Anforderungen: Wie eilig oder gehetzt war das Tempo der Aufgabe?'
    anchors:
    - Gering
    - Hoch
  performance:
    prompt: 'Leistung: Wie erfolgreich haben Sie das erreicht, was von Ihnen verlangt wurde?'
    anchors:
    - Gut
    - Schlecht
  effort:
    prompt: 'Anstrengung: Wie sehr mussten Sie sich anstrengen, um Ihre Leistung zu erreichen?'
    anchors:
    - Gering
    - Hoch
  frustration:
    prompt: 'Frustration: Wie unsicher, entmutigt, gereizt, gestresst und verärgert waren
      Sie?'
    anchors:
    - Gering
    - Hoch
  mental_demand_vs_physical_demand:
    prompt: Welche der beiden trug mehr zur Beanspruchung durch die Aufgabe bei?
    options:
      0: Geistige Anforderungen
      1: Körperliche Anforderungen
  mental_demand_vs_temporal_demand:
    prompt: Welche der beiden trug mehr zur Beanspruchung durch die Aufgabe bei?
    options:
      0: Geistige Anforderungen
      1: Zeitliche Anforderungen
  mental_demand_vs_performance:
    prompt: Welche der beiden trug mehr zur Beanspruchung durch die Aufgabe bei?
    options:
      0: Geistige Anforderungen
      1: Leistung
  mental_demand_vs_effort:
    prompt: Welche der beiden trug mehr zur Beanspruchung durch die Aufgabe bei?
    options:
      0: Geistige Anforderungen
      1: Anstrengung
  mental_demand_vs_frustration:
    prompt: Welche der beiden trug mehr zur Beanspruchung durch die Aufgabe bei?
    options:
      0: Geistige Anforderungen
      1: Frustration
  physical_demand_vs_temporal_demand:
    prompt: Welche der beiden trug mehr zur Beanspruchung durch die Aufgabe bei?
    options:
      0: Körperliche Anforderungen
      1: Zeitliche Anforderungen
  physical_demand_vs_performance:
    prompt: Welche der beiden trug mehr zur Beanspruchung durch die Aufgabe bei?
    options:
      0: Körperliche Anforderungen
      1: Leistung
  physical_demand_vs_effort:
    prompt: Welche der beiden trug mehr zur Beanspruchung durch die Aufgabe bei?
    options:
      0: Körperliche Anforderungen
      1: Anstrengung
  physical_demand_vs_frustration:
    prompt: Welche der beiden trug mehr zur Beanspruchung durch die Aufgabe bei?
    options:
      0: Körperliche Anforderungen
      1: Frustration
  temporal_demand_vs_performance:
    prompt: Welche der beiden trug mehr zur Beanspruchung durch die Aufgabe bei?
    options:
      0: Zeitliche Anforderungen
      1: Leistung
  temporal_demand_vs_effort:
    prompt: Welche der beiden trug mehr zur Beanspruchung durch die Aufgabe bei?
    options:
      0: Zeitliche Anforderungen
      1: Anstrengung
  temporal_demand_vs_frustration:
    prompt: Welche der beiden trug mehr zur Beanspruchung durch die Aufgabe bei?
    options:
      0: Zeitliche Anforderungen
      1: Frustration
  performance_vs_effort:
    prompt: Welche der beiden trug mehr zur Beanspruchung durch die Aufgabe bei?
    options:
      0: Leistung
      1: Anstrengung
  performance_vs_frustration:
    prompt: Welche der beiden trug mehr zur Beanspruchung durch die Aufgabe bei?
    options:
      0: Leistung
      1: Frustration
  effort_vs_frustration:
    prompt: Welche der beiden trug mehr zur Beanspruchung durch die Aufgabe bei?
    options:
      0: Anstrengung
      1: Frustration
