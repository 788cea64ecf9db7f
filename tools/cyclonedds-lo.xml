<?xml version="1.0" encoding="UTF-8"?>
<!-- CycloneDDS (0.10/11) on loopback only: the `lo` interface, no multicast, SPDP by unicast to
     127.0.0.1 (the well-known ports of participant indices 0..MaxAutoParticipantIndex). For tests that must
     not touch a real network: CYCLONEDDS_URI=file://$PWD/tools/cyclonedds-lo.xml -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces>
        <NetworkInterface name="lo"/>
      </Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>20</MaxAutoParticipantIndex>
      <Peers>
        <Peer address="127.0.0.1"/>
      </Peers>
    </Discovery>
  </Domain>
</CycloneDDS>
