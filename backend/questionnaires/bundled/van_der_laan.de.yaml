# steerlab's own Deutsch wording of van_der_laan (bundled; its source says whose).
# The same format as a lab's wording file (backend/questionnaires/wordings.py),
# checked and applied by the same code; a lab's file for this questionnaire and
# language takes its place.
questionnaire: van_der_laan
language: de
source: ours (steerlab's translation; a German version by M. Kondzior, IAT/University of Stuttgart,
  is published on the authors' page hfes-europe.org/accept, its text is not bundled).
title: Ihre Beurteilung der Lenkunterstützung
instructions: Bitte beurteilen Sie die Unterstützung, die Sie in der gerade beendeten Fahrt
  am Lenkrad gespürt haben. Kreuzen Sie in jeder Zeile ein Kästchen an.
items:
  item_1:
    prompt: nützlich … nutzlos
    anchors:
    - nützlich
    - nutzlos
  item_2:
    prompt: angenehm … unangenehm
    anchors:
    - angenehm
    - unangenehm
  item_3:
    prompt: schlecht … gut
    anchors:
    - schlecht
    - gut
  item_4:
    prompt: nett … ärgerlich
    anchors:
    - nett
    - ärgerlich
  item_5:
    prompt: effektiv … überflüssig
    anchors:
    - effektiv
    - überflüssig
  item_6:
    prompt: irritierend … sympathisch
    anchors:
    - irritierend
    - sympathisch
  item_7:
    prompt: unterstützend … wertlos
    anchors:
    - unterstützend
    - wertlos
  item_8:
    prompt: unerwünscht … erwünscht
    anchors:
    - unerwünscht
    - erwünscht
  item_9:
    prompt: aktivierend … einschläfernd
    anchors:
    - aktivierend
    - einschläfernd
