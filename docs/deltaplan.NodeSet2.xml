<?xml version='1.0' encoding='utf-8'?>
<UANodeSet xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xmlns:uax="http://opcfoundation.org/UA/2008/02/Types.xsd" xmlns:xsd="http://www.w3.org/2001/XMLSchema" xmlns="http://opcfoundation.org/UA/2011/03/UANodeSet.xsd">
  <NamespaceUris>
    <Uri>urn:deltaplan:plc</Uri>
  </NamespaceUris>
  <Models>
    <Model ModelUri="urn:deltaplan:plc" Version="1.2">
      <RequiredModel ModelUri="http://opcfoundation.org/UA/" Version="1.04" />
    </Model>
  </Models>
  <Aliases>
    <Alias Alias="Boolean">i=1</Alias>
    <Alias Alias="Int32">i=6</Alias>
    <Alias Alias="UInt32">i=7</Alias>
    <Alias Alias="Double">i=11</Alias>
    <Alias Alias="String">i=12</Alias>
    <Alias Alias="Organizes">i=35</Alias>
    <Alias Alias="HasModellingRule">i=37</Alias>
    <Alias Alias="HasTypeDefinition">i=40</Alias>
    <Alias Alias="HasProperty">i=46</Alias>
    <Alias Alias="HasComponent">i=47</Alias>
    <Alias Alias="Argument">i=296</Alias>
  </Aliases>
  <UAObject NodeId="ns=1;s=DeltaRobot" BrowseName="1:DeltaRobot" ParentNodeId="i=85">
    <DisplayName>DeltaRobot</DisplayName>
    <Description>DeltaRobot</Description>
    <References>
      <Reference ReferenceType="Organizes" IsForward="false">i=85</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=58</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.InterfaceVersion</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.State</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.FaultText</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.LastError</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.Cycle</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.SampleCount</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.UploadedCount</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.CurrentIndex</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.TraceCount</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.ActualPositions</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.ActualVelocities</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.MaxChunkSamples</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.Capacity</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.PositionMin</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.PositionMax</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.VelocityMax</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.Heartbeat</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.WatchdogTimeout</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.MovesToStart</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.StreamState</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.StreamCapacity</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.StreamLowWater</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.StreamWriteIndex</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.StreamReadIndex</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.StreamEndIndex</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.StreamStopTime</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.BeginUpload</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.WriteChunk</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.Commit</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.Start</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.Stop</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.Abort</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.BeginStream</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.StreamWrite</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.EndStream</Reference>
      <Reference ReferenceType="HasComponent">ns=1;s=DeltaRobot.ReadTrace</Reference>
    </References>
  </UAObject>
  <UAVariable NodeId="ns=1;s=DeltaRobot.InterfaceVersion" BrowseName="1:InterfaceVersion" ParentNodeId="ns=1;s=DeltaRobot" DataType="String">
    <DisplayName>InterfaceVersion</DisplayName>
    <Description>version of this interface, 'major.minor'</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:String>1.2</uax:String>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.State" BrowseName="1:State" ParentNodeId="ns=1;s=DeltaRobot" DataType="Int32">
    <DisplayName>State</DisplayName>
    <Description>PlcState: 0 Idle, 1 Receiving, 2 Loaded, 3 Running, 4 Stopping, 5 Stopped, 6 Done, 7 Fault</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:Int32>0</uax:Int32>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.FaultText" BrowseName="1:FaultText" ParentNodeId="ns=1;s=DeltaRobot" DataType="String">
    <DisplayName>FaultText</DisplayName>
    <Description>why the PLC is in Fault; empty otherwise</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:String />
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.LastError" BrowseName="1:LastError" ParentNodeId="ns=1;s=DeltaRobot" DataType="String">
    <DisplayName>LastError</DisplayName>
    <Description>one line on the last refused method call (also without Fault)</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:String />
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.Cycle" BrowseName="1:Cycle" ParentNodeId="ns=1;s=DeltaRobot" DataType="Double">
    <DisplayName>Cycle</DisplayName>
    <Description>control cycle of the PLC [s]</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:Double>0.001</uax:Double>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.SampleCount" BrowseName="1:SampleCount" ParentNodeId="ns=1;s=DeltaRobot" DataType="UInt32">
    <DisplayName>SampleCount</DisplayName>
    <Description>samples announced by the last BeginUpload</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:UInt32>0</uax:UInt32>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.UploadedCount" BrowseName="1:UploadedCount" ParentNodeId="ns=1;s=DeltaRobot" DataType="UInt32">
    <DisplayName>UploadedCount</DisplayName>
    <Description>distinct samples written since BeginUpload</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:UInt32>0</uax:UInt32>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.CurrentIndex" BrowseName="1:CurrentIndex" ParentNodeId="ns=1;s=DeltaRobot" DataType="UInt32">
    <DisplayName>CurrentIndex</DisplayName>
    <Description>sample of the trajectory being commanded</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:UInt32>0</uax:UInt32>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.TraceCount" BrowseName="1:TraceCount" ParentNodeId="ns=1;s=DeltaRobot" DataType="UInt32">
    <DisplayName>TraceCount</DisplayName>
    <Description>cycles recorded in the trace of the last run</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:UInt32>0</uax:UInt32>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.ActualPositions" BrowseName="1:ActualPositions" ParentNodeId="ns=1;s=DeltaRobot" ValueRank="1" ArrayDimensions="5" DataType="Double">
    <DisplayName>ActualPositions</DisplayName>
    <Description>actual machine positions A1..A5 [machine units]</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:ListOfDouble>
        <uax:Double>315.12678732195286</uax:Double>
        <uax:Double>315.12678732195286</uax:Double>
        <uax:Double>315.12678732195286</uax:Double>
        <uax:Double>0.0</uax:Double>
        <uax:Double>0.0</uax:Double>
      </uax:ListOfDouble>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.ActualVelocities" BrowseName="1:ActualVelocities" ParentNodeId="ns=1;s=DeltaRobot" ValueRank="1" ArrayDimensions="5" DataType="Double">
    <DisplayName>ActualVelocities</DisplayName>
    <Description>actual machine velocities A1..A5 [machine units/s]</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:ListOfDouble>
        <uax:Double>0.0</uax:Double>
        <uax:Double>0.0</uax:Double>
        <uax:Double>0.0</uax:Double>
        <uax:Double>0.0</uax:Double>
        <uax:Double>0.0</uax:Double>
      </uax:ListOfDouble>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.MaxChunkSamples" BrowseName="1:MaxChunkSamples" ParentNodeId="ns=1;s=DeltaRobot" DataType="UInt32">
    <DisplayName>MaxChunkSamples</DisplayName>
    <Description>largest chunk (samples) WriteChunk / ReadTrace accept</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:UInt32>10000</uax:UInt32>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.Capacity" BrowseName="1:Capacity" ParentNodeId="ns=1;s=DeltaRobot" DataType="UInt32">
    <DisplayName>Capacity</DisplayName>
    <Description>largest trajectory (samples) the PLC can hold</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:UInt32>200000</uax:UInt32>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.PositionMin" BrowseName="1:PositionMin" ParentNodeId="ns=1;s=DeltaRobot" ValueRank="1" ArrayDimensions="5" DataType="Double">
    <DisplayName>PositionMin</DisplayName>
    <Description>lower machine position limits A1..A5 checked at Commit</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:ListOfDouble>
        <uax:Double>-3151.2678732195277</uax:Double>
        <uax:Double>-3151.2678732195277</uax:Double>
        <uax:Double>-3151.2678732195277</uax:Double>
        <uax:Double>-10119.6</uax:Double>
        <uax:Double>-2115.0</uax:Double>
      </uax:ListOfDouble>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.PositionMax" BrowseName="1:PositionMax" ParentNodeId="ns=1;s=DeltaRobot" ValueRank="1" ArrayDimensions="5" DataType="Double">
    <DisplayName>PositionMax</DisplayName>
    <Description>upper machine position limits A1..A5 checked at Commit</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:ListOfDouble>
        <uax:Double>3781.5214478634334</uax:Double>
        <uax:Double>3781.5214478634334</uax:Double>
        <uax:Double>3781.5214478634334</uax:Double>
        <uax:Double>10119.6</uax:Double>
        <uax:Double>2115.0</uax:Double>
      </uax:ListOfDouble>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.VelocityMax" BrowseName="1:VelocityMax" ParentNodeId="ns=1;s=DeltaRobot" ValueRank="1" ArrayDimensions="5" DataType="Double">
    <DisplayName>VelocityMax</DisplayName>
    <Description>|machine velocity| limits A1..A5 checked at Commit</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:ListOfDouble>
        <uax:Double>9453.803619658584</uax:Double>
        <uax:Double>9453.803619658584</uax:Double>
        <uax:Double>9453.803619658584</uax:Double>
        <uax:Double>8052.92181056372</uax:Double>
        <uax:Double>4469.070802020421</uax:Double>
      </uax:ListOfDouble>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.Heartbeat" BrowseName="1:Heartbeat" ParentNodeId="ns=1;s=DeltaRobot" DataType="UInt32" AccessLevel="3">
    <DisplayName>Heartbeat</DisplayName>
    <Description>written by the gateway while a run executes (a counter, a new value every HEARTBEAT_PERIOD); the PLC stops the motion when it stays the same for WatchdogTimeout</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:UInt32>0</uax:UInt32>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.WatchdogTimeout" BrowseName="1:WatchdogTimeout" ParentNodeId="ns=1;s=DeltaRobot" DataType="Double">
    <DisplayName>WatchdogTimeout</DisplayName>
    <Description>the heartbeat timeout of the PLC's watchdog [s]; 0 = no watchdog</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:Double>0.06</uax:Double>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.MovesToStart" BrowseName="1:MovesToStart" ParentNodeId="ns=1;s=DeltaRobot" DataType="Boolean">
    <DisplayName>MovesToStart</DisplayName>
    <Description>true: Start brings the axes to sample 0 itself, so the first sample need not be where the robot is (the simulated PLC without --start-tolerance)</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:Boolean>true</uax:Boolean>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.StreamState" BrowseName="1:StreamState" ParentNodeId="ns=1;s=DeltaRobot" DataType="Int32">
    <DisplayName>StreamState</DisplayName>
    <Description>StreamState: 0 Off, 1 Filling, 2 Streaming, 3 Ending, 4 Ended, 5 Holding, 6 Underrun, 7 Refused, 8 Stopped</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:Int32>0</uax:Int32>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.StreamCapacity" BrowseName="1:StreamCapacity" ParentNodeId="ns=1;s=DeltaRobot" DataType="UInt32">
    <DisplayName>StreamCapacity</DisplayName>
    <Description>samples the streaming ring buffer holds</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:UInt32>4000</uax:UInt32>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.StreamLowWater" BrowseName="1:StreamLowWater" ParentNodeId="ns=1;s=DeltaRobot" DataType="UInt32">
    <DisplayName>StreamLowWater</DisplayName>
    <Description>samples ahead of the commanded one the PLC needs for its feed hold; a stream not ended that reaches it stops (underrun)</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:UInt32>251</uax:UInt32>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.StreamWriteIndex" BrowseName="1:StreamWriteIndex" ParentNodeId="ns=1;s=DeltaRobot" DataType="UInt32">
    <DisplayName>StreamWriteIndex</DisplayName>
    <Description>samples written since BeginStream (the next StreamWrite's Index); advanced by the client's StreamWrite calls</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:UInt32>0</uax:UInt32>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.StreamReadIndex" BrowseName="1:StreamReadIndex" ParentNodeId="ns=1;s=DeltaRobot" DataType="UInt32">
    <DisplayName>StreamReadIndex</DisplayName>
    <Description>sample of the stream being commanded (advanced by the PLC)</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:UInt32>0</uax:UInt32>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.StreamEndIndex" BrowseName="1:StreamEndIndex" ParentNodeId="ns=1;s=DeltaRobot" DataType="UInt32">
    <DisplayName>StreamEndIndex</DisplayName>
    <Description>the final sample count given by EndStream; 0 = not ended</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:UInt32>0</uax:UInt32>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;s=DeltaRobot.StreamStopTime" BrowseName="1:StreamStopTime" ParentNodeId="ns=1;s=DeltaRobot" DataType="Double">
    <DisplayName>StreamStopTime</DisplayName>
    <Description>duration of the feed hold [s]</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=63</Reference>
    </References>
    <Value>
      <uax:Double>0.5</uax:Double>
    </Value>
  </UAVariable>
  <UAMethod NodeId="ns=1;s=DeltaRobot.BeginUpload" BrowseName="1:BeginUpload" ParentNodeId="ns=1;s=DeltaRobot">
    <DisplayName>BeginUpload</DisplayName>
    <Description>BeginUpload</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasProperty">ns=1;i=1</Reference>
    </References>
  </UAMethod>
  <UAVariable NodeId="ns=1;i=1" BrowseName="0:InputArguments" ParentNodeId="ns=1;s=DeltaRobot.BeginUpload" ValueRank="1" ArrayDimensions="0" DataType="Argument">
    <DisplayName>InputArguments</DisplayName>
    <Description>InputArguments</Description>
    <References>
      <Reference ReferenceType="HasProperty" IsForward="false">ns=1;s=DeltaRobot.BeginUpload</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=68</Reference>
      <Reference ReferenceType="HasModellingRule">i=78</Reference>
    </References>
    <Value>
      <uax:ListOfExtensionObject>
        <uax:ExtensionObject>
          <uax:TypeId>
            <uax:Identifier>i=297</uax:Identifier>
          </uax:TypeId>
          <uax:Body>
            <uax:Argument>
              <uax:Name>SampleCount</uax:Name>
              <uax:DataType>
                <uax:Identifier>i=7</uax:Identifier>
              </uax:DataType>
              <uax:ValueRank>-1</uax:ValueRank>
              <uax:ArrayDimensions />
              <uax:Description>
                <uax:Locale />
                <uax:Text>samples N of the trajectory</uax:Text>
              </uax:Description>
            </uax:Argument>
          </uax:Body>
        </uax:ExtensionObject>
        <uax:ExtensionObject>
          <uax:TypeId>
            <uax:Identifier>i=297</uax:Identifier>
          </uax:TypeId>
          <uax:Body>
            <uax:Argument>
              <uax:Name>Cycle</uax:Name>
              <uax:DataType>
                <uax:Identifier>i=11</uax:Identifier>
              </uax:DataType>
              <uax:ValueRank>-1</uax:ValueRank>
              <uax:ArrayDimensions />
              <uax:Description>
                <uax:Locale />
                <uax:Text>sample spacing [s]; must equal the PLC cycle</uax:Text>
              </uax:Description>
            </uax:Argument>
          </uax:Body>
        </uax:ExtensionObject>
      </uax:ListOfExtensionObject>
    </Value>
  </UAVariable>
  <UAMethod NodeId="ns=1;s=DeltaRobot.WriteChunk" BrowseName="1:WriteChunk" ParentNodeId="ns=1;s=DeltaRobot">
    <DisplayName>WriteChunk</DisplayName>
    <Description>WriteChunk</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasProperty">ns=1;i=2</Reference>
    </References>
  </UAMethod>
  <UAVariable NodeId="ns=1;i=2" BrowseName="0:InputArguments" ParentNodeId="ns=1;s=DeltaRobot.WriteChunk" ValueRank="1" ArrayDimensions="0" DataType="Argument">
    <DisplayName>InputArguments</DisplayName>
    <Description>InputArguments</Description>
    <References>
      <Reference ReferenceType="HasProperty" IsForward="false">ns=1;s=DeltaRobot.WriteChunk</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=68</Reference>
      <Reference ReferenceType="HasModellingRule">i=78</Reference>
    </References>
    <Value>
      <uax:ListOfExtensionObject>
        <uax:ExtensionObject>
          <uax:TypeId>
            <uax:Identifier>i=297</uax:Identifier>
          </uax:TypeId>
          <uax:Body>
            <uax:Argument>
              <uax:Name>Offset</uax:Name>
              <uax:DataType>
                <uax:Identifier>i=7</uax:Identifier>
              </uax:DataType>
              <uax:ValueRank>-1</uax:ValueRank>
              <uax:ArrayDimensions />
              <uax:Description>
                <uax:Locale />
                <uax:Text>index of the first sample of the chunk</uax:Text>
              </uax:Description>
            </uax:Argument>
          </uax:Body>
        </uax:ExtensionObject>
        <uax:ExtensionObject>
          <uax:TypeId>
            <uax:Identifier>i=297</uax:Identifier>
          </uax:TypeId>
          <uax:Body>
            <uax:Argument>
              <uax:Name>Positions</uax:Name>
              <uax:DataType>
                <uax:Identifier>i=11</uax:Identifier>
              </uax:DataType>
              <uax:ValueRank>1</uax:ValueRank>
              <uax:ArrayDimensions>
                <uax:UInt32>0</uax:UInt32>
              </uax:ArrayDimensions>
              <uax:Description>
                <uax:Locale />
                <uax:Text>5*count machine positions, sample-major</uax:Text>
              </uax:Description>
            </uax:Argument>
          </uax:Body>
        </uax:ExtensionObject>
        <uax:ExtensionObject>
          <uax:TypeId>
            <uax:Identifier>i=297</uax:Identifier>
          </uax:TypeId>
          <uax:Body>
            <uax:Argument>
              <uax:Name>Velocities</uax:Name>
              <uax:DataType>
                <uax:Identifier>i=11</uax:Identifier>
              </uax:DataType>
              <uax:ValueRank>1</uax:ValueRank>
              <uax:ArrayDimensions>
                <uax:UInt32>0</uax:UInt32>
              </uax:ArrayDimensions>
              <uax:Description>
                <uax:Locale />
                <uax:Text>5*count machine velocities, sample-major</uax:Text>
              </uax:Description>
            </uax:Argument>
          </uax:Body>
        </uax:ExtensionObject>
      </uax:ListOfExtensionObject>
    </Value>
  </UAVariable>
  <UAMethod NodeId="ns=1;s=DeltaRobot.Commit" BrowseName="1:Commit" ParentNodeId="ns=1;s=DeltaRobot">
    <DisplayName>Commit</DisplayName>
    <Description>Commit</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasProperty">ns=1;i=3</Reference>
    </References>
  </UAMethod>
  <UAVariable NodeId="ns=1;i=3" BrowseName="0:InputArguments" ParentNodeId="ns=1;s=DeltaRobot.Commit" ValueRank="1" ArrayDimensions="0" DataType="Argument">
    <DisplayName>InputArguments</DisplayName>
    <Description>InputArguments</Description>
    <References>
      <Reference ReferenceType="HasProperty" IsForward="false">ns=1;s=DeltaRobot.Commit</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=68</Reference>
      <Reference ReferenceType="HasModellingRule">i=78</Reference>
    </References>
    <Value>
      <uax:ListOfExtensionObject>
        <uax:ExtensionObject>
          <uax:TypeId>
            <uax:Identifier>i=297</uax:Identifier>
          </uax:TypeId>
          <uax:Body>
            <uax:Argument>
              <uax:Name>Crc32</uax:Name>
              <uax:DataType>
                <uax:Identifier>i=7</uax:Identifier>
              </uax:DataType>
              <uax:ValueRank>-1</uax:ValueRank>
              <uax:ArrayDimensions />
              <uax:Description>
                <uax:Locale />
                <uax:Text>CRC-32 of the whole trajectory (see crc32_of)</uax:Text>
              </uax:Description>
            </uax:Argument>
          </uax:Body>
        </uax:ExtensionObject>
      </uax:ListOfExtensionObject>
    </Value>
  </UAVariable>
  <UAMethod NodeId="ns=1;s=DeltaRobot.Start" BrowseName="1:Start" ParentNodeId="ns=1;s=DeltaRobot">
    <DisplayName>Start</DisplayName>
    <Description>Start</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
    </References>
  </UAMethod>
  <UAMethod NodeId="ns=1;s=DeltaRobot.Stop" BrowseName="1:Stop" ParentNodeId="ns=1;s=DeltaRobot">
    <DisplayName>Stop</DisplayName>
    <Description>Stop</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
    </References>
  </UAMethod>
  <UAMethod NodeId="ns=1;s=DeltaRobot.Abort" BrowseName="1:Abort" ParentNodeId="ns=1;s=DeltaRobot">
    <DisplayName>Abort</DisplayName>
    <Description>Abort</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
    </References>
  </UAMethod>
  <UAMethod NodeId="ns=1;s=DeltaRobot.BeginStream" BrowseName="1:BeginStream" ParentNodeId="ns=1;s=DeltaRobot">
    <DisplayName>BeginStream</DisplayName>
    <Description>BeginStream</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasProperty">ns=1;i=4</Reference>
    </References>
  </UAMethod>
  <UAVariable NodeId="ns=1;i=4" BrowseName="0:InputArguments" ParentNodeId="ns=1;s=DeltaRobot.BeginStream" ValueRank="1" ArrayDimensions="0" DataType="Argument">
    <DisplayName>InputArguments</DisplayName>
    <Description>InputArguments</Description>
    <References>
      <Reference ReferenceType="HasProperty" IsForward="false">ns=1;s=DeltaRobot.BeginStream</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=68</Reference>
      <Reference ReferenceType="HasModellingRule">i=78</Reference>
    </References>
    <Value>
      <uax:ListOfExtensionObject>
        <uax:ExtensionObject>
          <uax:TypeId>
            <uax:Identifier>i=297</uax:Identifier>
          </uax:TypeId>
          <uax:Body>
            <uax:Argument>
              <uax:Name>Cycle</uax:Name>
              <uax:DataType>
                <uax:Identifier>i=11</uax:Identifier>
              </uax:DataType>
              <uax:ValueRank>-1</uax:ValueRank>
              <uax:ArrayDimensions />
              <uax:Description>
                <uax:Locale />
                <uax:Text>sample spacing [s]; must equal the PLC cycle</uax:Text>
              </uax:Description>
            </uax:Argument>
          </uax:Body>
        </uax:ExtensionObject>
      </uax:ListOfExtensionObject>
    </Value>
  </UAVariable>
  <UAMethod NodeId="ns=1;s=DeltaRobot.StreamWrite" BrowseName="1:StreamWrite" ParentNodeId="ns=1;s=DeltaRobot">
    <DisplayName>StreamWrite</DisplayName>
    <Description>StreamWrite</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasProperty">ns=1;i=5</Reference>
    </References>
  </UAMethod>
  <UAVariable NodeId="ns=1;i=5" BrowseName="0:InputArguments" ParentNodeId="ns=1;s=DeltaRobot.StreamWrite" ValueRank="1" ArrayDimensions="0" DataType="Argument">
    <DisplayName>InputArguments</DisplayName>
    <Description>InputArguments</Description>
    <References>
      <Reference ReferenceType="HasProperty" IsForward="false">ns=1;s=DeltaRobot.StreamWrite</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=68</Reference>
      <Reference ReferenceType="HasModellingRule">i=78</Reference>
    </References>
    <Value>
      <uax:ListOfExtensionObject>
        <uax:ExtensionObject>
          <uax:TypeId>
            <uax:Identifier>i=297</uax:Identifier>
          </uax:TypeId>
          <uax:Body>
            <uax:Argument>
              <uax:Name>Index</uax:Name>
              <uax:DataType>
                <uax:Identifier>i=7</uax:Identifier>
              </uax:DataType>
              <uax:ValueRank>-1</uax:ValueRank>
              <uax:ArrayDimensions />
              <uax:Description>
                <uax:Locale />
                <uax:Text>absolute index of the first sample: must equal StreamWriteIndex</uax:Text>
              </uax:Description>
            </uax:Argument>
          </uax:Body>
        </uax:ExtensionObject>
        <uax:ExtensionObject>
          <uax:TypeId>
            <uax:Identifier>i=297</uax:Identifier>
          </uax:TypeId>
          <uax:Body>
            <uax:Argument>
              <uax:Name>Positions</uax:Name>
              <uax:DataType>
                <uax:Identifier>i=11</uax:Identifier>
              </uax:DataType>
              <uax:ValueRank>1</uax:ValueRank>
              <uax:ArrayDimensions>
                <uax:UInt32>0</uax:UInt32>
              </uax:ArrayDimensions>
              <uax:Description>
                <uax:Locale />
                <uax:Text>5*count machine positions, sample-major</uax:Text>
              </uax:Description>
            </uax:Argument>
          </uax:Body>
        </uax:ExtensionObject>
        <uax:ExtensionObject>
          <uax:TypeId>
            <uax:Identifier>i=297</uax:Identifier>
          </uax:TypeId>
          <uax:Body>
            <uax:Argument>
              <uax:Name>Velocities</uax:Name>
              <uax:DataType>
                <uax:Identifier>i=11</uax:Identifier>
              </uax:DataType>
              <uax:ValueRank>1</uax:ValueRank>
              <uax:ArrayDimensions>
                <uax:UInt32>0</uax:UInt32>
              </uax:ArrayDimensions>
              <uax:Description>
                <uax:Locale />
                <uax:Text>5*count machine velocities, sample-major</uax:Text>
              </uax:Description>
            </uax:Argument>
          </uax:Body>
        </uax:ExtensionObject>
        <uax:ExtensionObject>
          <uax:TypeId>
            <uax:Identifier>i=297</uax:Identifier>
          </uax:TypeId>
          <uax:Body>
            <uax:Argument>
              <uax:Name>Crc32</uax:Name>
              <uax:DataType>
                <uax:Identifier>i=7</uax:Identifier>
              </uax:DataType>
              <uax:ValueRank>-1</uax:ValueRank>
              <uax:ArrayDimensions />
              <uax:Description>
                <uax:Locale />
                <uax:Text>CRC-32 of these samples (see crc32_of)</uax:Text>
              </uax:Description>
            </uax:Argument>
          </uax:Body>
        </uax:ExtensionObject>
      </uax:ListOfExtensionObject>
    </Value>
  </UAVariable>
  <UAMethod NodeId="ns=1;s=DeltaRobot.EndStream" BrowseName="1:EndStream" ParentNodeId="ns=1;s=DeltaRobot">
    <DisplayName>EndStream</DisplayName>
    <Description>EndStream</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasProperty">ns=1;i=6</Reference>
    </References>
  </UAMethod>
  <UAVariable NodeId="ns=1;i=6" BrowseName="0:InputArguments" ParentNodeId="ns=1;s=DeltaRobot.EndStream" ValueRank="1" ArrayDimensions="0" DataType="Argument">
    <DisplayName>InputArguments</DisplayName>
    <Description>InputArguments</Description>
    <References>
      <Reference ReferenceType="HasProperty" IsForward="false">ns=1;s=DeltaRobot.EndStream</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=68</Reference>
      <Reference ReferenceType="HasModellingRule">i=78</Reference>
    </References>
    <Value>
      <uax:ListOfExtensionObject>
        <uax:ExtensionObject>
          <uax:TypeId>
            <uax:Identifier>i=297</uax:Identifier>
          </uax:TypeId>
          <uax:Body>
            <uax:Argument>
              <uax:Name>FinalCount</uax:Name>
              <uax:DataType>
                <uax:Identifier>i=7</uax:Identifier>
              </uax:DataType>
              <uax:ValueRank>-1</uax:ValueRank>
              <uax:ArrayDimensions />
              <uax:Description>
                <uax:Locale />
                <uax:Text>samples of the whole stream: must equal StreamWriteIndex</uax:Text>
              </uax:Description>
            </uax:Argument>
          </uax:Body>
        </uax:ExtensionObject>
      </uax:ListOfExtensionObject>
    </Value>
  </UAVariable>
  <UAMethod NodeId="ns=1;s=DeltaRobot.ReadTrace" BrowseName="1:ReadTrace" ParentNodeId="ns=1;s=DeltaRobot">
    <DisplayName>ReadTrace</DisplayName>
    <Description>ReadTrace</Description>
    <References>
      <Reference ReferenceType="HasComponent" IsForward="false">ns=1;s=DeltaRobot</Reference>
      <Reference ReferenceType="HasProperty">ns=1;i=7</Reference>
      <Reference ReferenceType="HasProperty">ns=1;i=8</Reference>
    </References>
  </UAMethod>
  <UAVariable NodeId="ns=1;i=7" BrowseName="0:InputArguments" ParentNodeId="ns=1;s=DeltaRobot.ReadTrace" ValueRank="1" ArrayDimensions="0" DataType="Argument">
    <DisplayName>InputArguments</DisplayName>
    <Description>InputArguments</Description>
    <References>
      <Reference ReferenceType="HasProperty" IsForward="false">ns=1;s=DeltaRobot.ReadTrace</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=68</Reference>
      <Reference ReferenceType="HasModellingRule">i=78</Reference>
    </References>
    <Value>
      <uax:ListOfExtensionObject>
        <uax:ExtensionObject>
          <uax:TypeId>
            <uax:Identifier>i=297</uax:Identifier>
          </uax:TypeId>
          <uax:Body>
            <uax:Argument>
              <uax:Name>Offset</uax:Name>
              <uax:DataType>
                <uax:Identifier>i=7</uax:Identifier>
              </uax:DataType>
              <uax:ValueRank>-1</uax:ValueRank>
              <uax:ArrayDimensions />
              <uax:Description>
                <uax:Locale />
                <uax:Text>first recorded cycle</uax:Text>
              </uax:Description>
            </uax:Argument>
          </uax:Body>
        </uax:ExtensionObject>
        <uax:ExtensionObject>
          <uax:TypeId>
            <uax:Identifier>i=297</uax:Identifier>
          </uax:TypeId>
          <uax:Body>
            <uax:Argument>
              <uax:Name>Count</uax:Name>
              <uax:DataType>
                <uax:Identifier>i=7</uax:Identifier>
              </uax:DataType>
              <uax:ValueRank>-1</uax:ValueRank>
              <uax:ArrayDimensions />
              <uax:Description>
                <uax:Locale />
                <uax:Text>cycles to read (at most MaxChunkSamples)</uax:Text>
              </uax:Description>
            </uax:Argument>
          </uax:Body>
        </uax:ExtensionObject>
      </uax:ListOfExtensionObject>
    </Value>
  </UAVariable>
  <UAVariable NodeId="ns=1;i=8" BrowseName="0:OutputArguments" ParentNodeId="ns=1;s=DeltaRobot.ReadTrace" ValueRank="1" ArrayDimensions="0" DataType="Argument">
    <DisplayName>OutputArguments</DisplayName>
    <Description>OutputArguments</Description>
    <References>
      <Reference ReferenceType="HasProperty" IsForward="false">ns=1;s=DeltaRobot.ReadTrace</Reference>
      <Reference ReferenceType="HasTypeDefinition">i=68</Reference>
      <Reference ReferenceType="HasModellingRule">i=78</Reference>
    </References>
    <Value>
      <uax:ListOfExtensionObject>
        <uax:ExtensionObject>
          <uax:TypeId>
            <uax:Identifier>i=297</uax:Identifier>
          </uax:TypeId>
          <uax:Body>
            <uax:Argument>
              <uax:Name>Positions</uax:Name>
              <uax:DataType>
                <uax:Identifier>i=11</uax:Identifier>
              </uax:DataType>
              <uax:ValueRank>1</uax:ValueRank>
              <uax:ArrayDimensions>
                <uax:UInt32>0</uax:UInt32>
              </uax:ArrayDimensions>
              <uax:Description>
                <uax:Locale />
                <uax:Text>5*count actual machine positions, sample-major</uax:Text>
              </uax:Description>
            </uax:Argument>
          </uax:Body>
        </uax:ExtensionObject>
        <uax:ExtensionObject>
          <uax:TypeId>
            <uax:Identifier>i=297</uax:Identifier>
          </uax:TypeId>
          <uax:Body>
            <uax:Argument>
              <uax:Name>Velocities</uax:Name>
              <uax:DataType>
                <uax:Identifier>i=11</uax:Identifier>
              </uax:DataType>
              <uax:ValueRank>1</uax:ValueRank>
              <uax:ArrayDimensions>
                <uax:UInt32>0</uax:UInt32>
              </uax:ArrayDimensions>
              <uax:Description>
                <uax:Locale />
                <uax:Text>5*count actual machine velocities, sample-major</uax:Text>
              </uax:Description>
            </uax:Argument>
          </uax:Body>
        </uax:ExtensionObject>
      </uax:ListOfExtensionObject>
    </Value>
  </UAVariable>
</UANodeSet>
