# A protocol a lab might write: the paper's three conditions and a fourth, TLC with its
# gain K_cbg doubled, one test drive each on the 3 m road, at 100 km/h instead of 130.
name: four_laws
title: "MAN, REF, TLC and TLC with K_cbg doubled, at 100 km/h"
conditions:
  - name: MAN
    law: man
  - name: REF
    law: ref
  - name: TLC
    law: tlc
  - name: TLC2
    law: tlc
    label: "TLC-based guidance with K_cbg = 0.6 N·m (twice the paper's)"
    parameters:
      gain: 0.6
lane_widths:
  normal: 3.0
block:
  trials:
    - kind: test
      lane_width: normal
counterbalancing:
  condition_order: fixed
  width_orders:
    - [normal]
questionnaires:
  - name: nausea
    after: every_trial
  - name: van_der_laan
    after: guidance_trial
breaks:
  after_each_block: false
trial:
  road: oudshoorn2018
  speed: 27.77777777777778
