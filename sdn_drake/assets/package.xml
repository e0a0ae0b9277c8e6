<?xml version="1.0"?>
<!-- Lets Drake's parser resolve package://sdn_drake/... URLs to this folder. -->
<package format="2">
  <name>sdn_drake</name>
  <version>0.1.0</version>
  <description>Robot and scene descriptions written for sdn-drake.</description>
  <maintainer email="sdn-drake@example.invalid">sdn-drake</maintainer>
  <license>BSD-3-Clause</license>
</package>
