# steerlab's own Nederlands wording of nasa_tlx (bundled; its source says whose).
# The same format as a lab's wording file (backend/questionnaires/wordings.py),
# checked and applied by the same code; a lab's file for this questionnaire and
# language takes its place.
questionnaire: nasa_tlx
language: nl
source: ours (steerlab's translation of the English wording; we know of no published, validated
  Dutch NASA-TLX to bundle).
title: NASA Task Load Index
instructions: Beoordeel de rit die u zojuist heeft gereden op elk van de zes schalen door
  de lijn te markeren op het punt dat het best bij uw ervaring past.
items:
  mental_demand:
    prompt: 'Mentale belasting: Hoe mentaal veeleisend was de taak?'
    anchors:
    - Laag
    - Hoog
  physical_demand:
    prompt: 'Fysieke belasting: Hoe lichamelijk veeleisend was de taak?'
    anchors:
    - Laag
    - Hoog
  temporal_demand:
    prompt: 'Tijdsdruk: Hoe gehaast of opgejaagd was het tempo van de taak?'
    anchors:
    - Laag
    - Hoog
  performance:
    prompt: 'Prestatie: Hoe goed slaagde u erin te doen wat er van u gevraagd werd?'
    anchors:
    - Goed
    - Slecht
  effort:
    prompt: 'Inspanning: Hoe hard moest u werken om uw prestatieniveau te bereiken?'
    anchors:
    - Laag
    - Hoog
  frustration:
    prompt: 'Frustratie: Hoe onzeker, ontmoedigd, geïrriteerd, gestrest en geërgerd was u?'
    anchors:
    - Laag
    - Hoog
  mental_demand_vs_physical_demand:
    prompt: Welke van de twee droeg meer bij aan de belasting van de taak?
    options:
      0: Mentale belasting
      1: Fysieke belasting
  mental_demand_vs_temporal_demand:
    prompt: Welke van de twee droeg meer bij aan de belasting van de taak?
    options:
      0: Mentale belasting
      1: Tijdsdruk
  mental_demand_vs_performance:
    prompt: Welke van de twee droeg meer bij aan de belasting van de taak?
    options:
      0: Mentale belasting
      1: Prestatie
  mental_demand_vs_effort:
    prompt: Welke van de twee droeg meer bij aan de belasting van de taak?
    options:
      0: Mentale belasting
      1: Inspanning
  mental_demand_vs_frustration:
    prompt: Welke van de twee droeg meer bij aan de belasting van de taak?
    options:
      0: Mentale belasting
      1: Frustratie
  physical_demand_vs_temporal_demand:
    prompt: Welke van de twee droeg meer bij aan de belasting van de taak?
    options:
      0: Fysieke belasting
      1: Tijdsdruk
  physical_demand_vs_performance:
    prompt: Welke van de twee droeg meer bij aan de belasting van de taak?
    options:
      0: Fysieke belasting
      1: Prestatie
  physical_demand_vs_effort:
    prompt: Welke van de twee droeg meer bij aan de belasting van de taak?
    options:
      0: Fysieke belasting
      1: Inspanning
  physical_demand_vs_frustration:
    prompt: Welke van de twee droeg meer bij aan de belasting van de taak?
    options:
      0: Fysieke belasting
      1: Frustratie
  temporal_demand_vs_performance:
    prompt: Welke van de twee droeg meer bij aan de belasting van de taak?
    options:
      0: Tijdsdruk
      1: Prestatie
  temporal_demand_vs_effort:
    prompt: Welke van de twee droeg meer bij aan de belasting van de taak?
    options:
      0: Tijdsdruk
      1: Inspanning
  temporal_demand_vs_frustration:
    prompt: Welke van de twee droeg meer bij aan de belasting van de taak?
    options:
      0: Tijdsdruk
      1: Frustratie
  performance_vs_effort:
    prompt: Welke van de twee droeg meer bij aan de belasting van de taak?
    options:
      0: Prestatie
      1: Inspanning
  performance_vs_frustration:
    prompt: Welke van de twee droeg meer bij aan de belasting van de taak?
    options:
      0: Prestatie
      1: Frustratie
  effort_vs_frustration:
    prompt: Welke van de twee droeg meer bij aan de belasting van de taak?
    options:
      0: Inspanning
      1: Frustratie
